"""Before ``fly`` starts a simulator: nothing may already be talking on its ports.

A stub or PX4 SITL left over from an earlier flight (its controller killed) keeps
sending telemetry to the ports the next flight listens on. Flown over it, the new
controller would take the leftover's vehicles for its own, arm them, and abort when
the identities clash. So before the simulator starts, every port the flight will
listen on is bound and listened to for :data:`PROBE_WAIT` wall seconds: a datagram
there, or a port another process holds, refuses the flight with one line saying which.
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
from collections.abc import Sequence

from swarm_ctl.mavlink.links import Link

#: Wall seconds of listening. PX4 and the stub send a HEARTBEAT at least once a second
#: of their time (and run at least at real time), their position streams far faster.
PROBE_WAIT = 1.2


class PortsInUse(Exception):
    """Something else already uses the ports a flight needs; the message says what."""


async def ensure_quiet(links: Sequence[Link], wait: float = PROBE_WAIT) -> None:
    """Raise :class:`PortsInUse` if any ``udpin`` link's port is held by another process
    or receives a datagram within ``wait`` wall seconds; other links are not probed."""
    probed = {link.port: link for link in links if link.kind == "udpin"}  # shared: once
    if not probed:
        return
    socks: list[socket.socket] = []
    try:
        for link in probed.values():
            socks.append(_bind(link))
        heard = await _first_datagram(socks, wait)
    finally:
        for sock in socks:
            sock.close()
    if heard is not None:
        port, sender = heard
        raise PortsInUse(
            f"UDP port {port} already receives MAVLink from {sender[0]}:{sender[1]}: a "
            "simulator or vehicle from an earlier run is still sending there (stop it, "
            "or fly on other ports with --base-port)"
        )


def _bind(link: Link) -> socket.socket:
    family = socket.AF_INET6 if ":" in link.host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_DGRAM)
    sock.setblocking(False)
    try:
        sock.bind((link.host, link.port))
    except OSError as exc:
        sock.close()
        raise PortsInUse(
            f"UDP port {link.port} is held by another process ({exc.strerror}): another "
            "swarm-ctl or simulator is running there (stop it, or use --base-port)"
        ) from None
    return sock


async def _first_datagram(
    socks: Sequence[socket.socket], wait: float
) -> tuple[int, tuple[str, int]] | None:
    """(port, sender) of the first datagram on any of ``socks`` within ``wait`` s."""
    loop = asyncio.get_running_loop()
    found: asyncio.Future[tuple[int, tuple[str, int]]] = loop.create_future()

    def readable(sock: socket.socket) -> None:
        with contextlib.suppress(OSError):
            _, sender = sock.recvfrom(65535)
            if not found.done():
                found.set_result((int(sock.getsockname()[1]), sender[:2]))

    for sock in socks:
        loop.add_reader(sock.fileno(), readable, sock)
    try:
        return await asyncio.wait_for(found, wait)
    except TimeoutError:
        return None
    finally:
        for sock in socks:
            loop.remove_reader(sock.fileno())
