"""Link URLs: where each vehicle's MAVLink stream comes from.

Accepted forms (MAVSDK's spelling, so the same strings work with both tools):

- ``udpin://0.0.0.0:14540``  listen; the vehicle sends to us (PX4 SITL's API link)
- ``udpout://10.0.0.2:14540`` send to the vehicle; it answers to our source port
- ``tcp://host:5760``         connect to a TCP server (PX4 SITL's simulator link, MAVProxy)
- ``serial:///dev/ttyUSB0:57600`` a telemetry radio or a wired autopilot

Parsing is pure so the mission model can reject a bad URL before anything opens.
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass
from typing import Literal

LinkKind = Literal["udpin", "udpout", "tcp", "serial"]


class LinkError(ValueError):
    """A link URL that cannot be used."""


@dataclass(frozen=True)
class Link:
    """A parsed link URL."""

    kind: LinkKind
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"serial://{self.device}:{self.baud}"
        return f"{self.kind}://{self.host}:{self.port}"


#: PX4 SITL's first API link port: instance i sends to 127.0.0.1:(SITL_BASE_PORT + i).
SITL_BASE_PORT = 14540


#: The last PX4 SITL instance with an API port of its own: ``px4-rc.mavlink``
#: (ROMFS/px4fmu_common/init.d-posix) sends instance i to 14540 + i and every instance
#: past 9 to 14549 as well, one port for all of them, told apart by system id.
PX4_LAST_OWN_PORT = 9


def default_link(index: int, base_port: int = SITL_BASE_PORT) -> Link:
    """One port per vehicle: vehicle i sends its API link to 127.0.0.1:(base_port + i)
    (PX4 SITL's scheme up to instance 9, the bundled stub's for any number)."""
    return Link("udpin", "0.0.0.0", base_port + index)


def px4_sitl_link(index: int, base_port: int = SITL_BASE_PORT) -> Link:
    """PX4 SITL's own scheme: instance i sends to base_port + i, and from instance 9 on
    every instance sends to base_port + 9 (14549), a link they share."""
    return Link("udpin", "0.0.0.0", base_port + min(index, PX4_LAST_OWN_PORT))


def _host_port(rest: str, url: str) -> tuple[str, int]:
    host, sep, port_text = rest.rpartition(":")
    if not sep or not host:
        raise LinkError(f"link {url!r}: expected HOST:PORT after the scheme")
    host = host.strip("[]")
    if not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise LinkError(f"link {url!r}: port {port_text!r} is not a number in 1..65535")
    if not host.replace("-", "").replace(".", "").replace(":", "").isalnum():
        raise LinkError(f"link {url!r}: {host!r} is not a host name or address")
    try:
        ipaddress.ip_address(host)
    except ValueError:
        if host[0].isdigit() and host.replace(".", "").isdigit():
            raise LinkError(f"link {url!r}: {host!r} is not a valid IP address") from None
    return host, int(port_text)


def parse_link(url: str) -> Link:
    """Parse a link URL; raise :class:`LinkError` naming what is wrong."""
    scheme, sep, rest = url.partition("://")
    if not sep:
        raise LinkError(f"link {url!r}: expected SCHEME://..., e.g. udpin://0.0.0.0:14540")
    if scheme in ("udpin", "udpout", "tcp"):
        host, port = _host_port(rest, url)
        return Link(scheme, host, port)  # type: ignore[arg-type]
    if scheme == "serial":
        device, sep, baud = rest.rpartition(":")
        if not sep or not device.startswith("/") or not baud.isdigit():
            raise LinkError(f"link {url!r}: expected serial:///dev/DEVICE:BAUD")
        return Link("serial", device=device, baud=int(baud))
    raise LinkError(f"link {url!r}: unknown scheme {scheme!r} (udpin, udpout, tcp, serial)")
