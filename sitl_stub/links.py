"""One MAVLink link of every vehicle: its UDP endpoint and partner, with the faults on each
datagram.

Like a PX4 SITL MAVLink instance, each vehicle has its own socket on each link and sends
to its target until it hears from someone, then latches the first sender's address as its
partner (``mavlink_receiver.cpp``, per instance). On the API link the target port is the
wiring's (:func:`target_ports`): base_port + i by default; one port for all
(``--shared-port``: a radio, a router endpoint); or PX4 SITL's own scheme
(``--px4-ports``). On the ground-station link every vehicle sends to 127.0.0.1:14550. A
vehicle's frames of one tick go out bundled, in datagrams of at most MAX_DATAGRAM bytes,
as PX4 sends them.
"""

from __future__ import annotations

import asyncio
import socket
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .faults import LinkFaults

#: Link ids: the API/offboard link (PX4 SITL's ``-m onboard`` instance) and the
#: ground-station link (its normal-mode instance), as ``px4-rc.mavlink`` starts them.
API_LINK, GCS_LINK = 0, 1
API_BASE_PORT = 14540  # vehicle i's API link sends to this + i (PX4: 14540 + i)
GCS_PORT = 14550  # every vehicle's ground-station link sends here (QGroundControl listens)
PX4_GCS_BIND_BASE_PORT = 18570  # where PX4 SITL binds instance i's GCS link (18570 + i)
MAX_DATAGRAM = 1400
MIN_LATENCY_RECHECK = 0.002  # wall s between looks at a simulated clock that lags
FAST_PATH_FRAMES = 8  # fewer frames than this fit one datagram whatever the messages
Address = tuple[str | Any, int]
Deliver = Callable[[int, bytes, Address], None]


@dataclass
class Traffic:
    """Datagram and message counters, and the last handler error (for the report)."""

    datagrams_in: int = 0
    datagrams_out: int = 0
    messages_out: int = 0
    socket_errors: int = 0
    handler_errors: int = 0
    unsigned_dropped: int = 0
    last_error: str = ""


#: PX4 SITL's last API port of its own: ``px4-rc.mavlink`` (ROMFS/px4fmu_common/init.d-posix)
#: sends instance i to 14540 + i, and every instance past 9 to 14549 as well.
PX4_LAST_OWN_PORT_INSTANCE = 9


def target_ports(n: int, base_port: int, shared_port: int | None, px4_ports: bool) -> list[int]:
    """Where each of ``n`` vehicles sends until it hears a partner: ``shared_port`` for
    all, or PX4's scheme (base_port + min(i, 9); 14540 + i, then 14549, at the default
    base), or base_port + i."""
    if shared_port is not None:
        return [shared_port] * n
    if px4_ports:
        return [base_port + min(i, PX4_LAST_OWN_PORT_INSTANCE) for i in range(n)]
    return [base_port + i for i in range(n)]


class Endpoint:
    """One vehicle's UDP socket, drained on every readiness callback.

    PX4's MAVLink receiver thread reads everything the socket holds; asyncio's datagram
    transport reads one datagram per loop iteration, which after a stall would leave the
    vehicles flying on setpoints as old as the stall while fresher ones wait unread.
    """

    DRAIN_MAX = 1024  # datagrams per callback, so one flooded vehicle cannot starve the rest

    def __init__(
        self, index: int, port: int, receive: Deliver, on_error: Callable[[], None]
    ) -> None:
        self.index = index
        self._receive = receive
        self._on_error = on_error
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setblocking(False)
            self.sock.bind(("0.0.0.0", port))
        except OSError:
            self.sock.close()
            raise
        self.port = int(self.sock.getsockname()[1])
        self._loop = asyncio.get_running_loop()
        self._loop.add_reader(self.sock.fileno(), self._read_ready)

    def _read_ready(self) -> None:
        for _ in range(self.DRAIN_MAX):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ICMP port unreachable: nobody listening yet
                self._on_error()
                return
            self._receive(self.index, data, addr)

    @property
    def closed(self) -> bool:
        return self.sock.fileno() < 0

    def sendto(self, data: bytes, addr: tuple[str, int]) -> None:
        """Send one datagram (OSError when the kernel refuses it)."""
        self.sock.sendto(data, addr)

    def close(self) -> None:
        if not self.closed:
            self._loop.remove_reader(self.sock.fileno())
            self.sock.close()


class Links:
    """One link of every vehicle: endpoints and partners; loss and latency applied both ways.

    The faults are the vehicle's, shared by all its links: a killed vehicle is silent on
    every one, and a vehicle's extra loss is its radio's."""

    def __init__(
        self,
        targets: list[tuple[str, int]],
        faults: LinkFaults,
        deliver: Deliver,
        traffic: Traffic | None = None,
        speed: float = 1.0,
        sim_now: Callable[[], float] | None = None,
    ) -> None:
        """Vehicle i sends to ``targets[i]`` until it latches a partner;
        ``deliver(i, data, sender)`` gets each datagram that reaches vehicle i;
        ``speed`` (simulated s per wall s) estimates the wall time of the plan's latency,
        and ``sim_now`` (the simulated clock) decides when it has passed."""
        self.faults = faults
        self.speed = speed
        self._sim_now = sim_now
        self.traffic = Traffic() if traffic is None else traffic
        self.targets = [port for _, port in targets]  # where each sends until latched
        self.partners: list[tuple[str, int]] = list(targets)
        self.latched = [False] * len(targets)
        self.endpoints: list[Endpoint] = []
        self._deliver = deliver

    def open(self, bind_base_port: int) -> None:
        """Bind vehicle i to bind_base_port + i (every one to an ephemeral port if 0)."""
        for i in range(len(self.partners)):
            port = bind_base_port + i if bind_base_port else 0
            self.endpoints.append(Endpoint(i, port, self.received, self._socket_error))

    def close(self) -> None:
        for endpoint in self.endpoints:
            endpoint.close()

    @property
    def local_ports(self) -> list[int]:
        return [endpoint.port for endpoint in self.endpoints]

    def latch(self, i: int, sender: Address) -> bool:
        """Make the first sender vehicle i hears its partner; True if this one was it."""
        if self.latched[i]:
            return False
        self.latched[i] = True
        self.partners[i] = (str(sender[0]), int(sender[1]))
        return True

    # ------------------------------------------------------------ sending
    def send(self, i: int, frames: list[bytes]) -> None:
        """Bundle frames into datagrams (≤ MAX_DATAGRAM) and send them to the partner."""
        self.traffic.messages_out += len(frames)
        if len(frames) < FAST_PATH_FRAMES and self.faults.clean():
            self._transmit(i, b"".join(frames))
            return
        chunk: list[bytes] = []
        size = 0
        for frame in frames:
            if size + len(frame) > MAX_DATAGRAM and chunk:
                self._send_datagram(i, b"".join(chunk))
                chunk, size = [], 0
            chunk.append(frame)
            size += len(frame)
        if chunk:
            self._send_datagram(i, b"".join(chunk))

    def _send_datagram(self, i: int, data: bytes) -> None:
        if self.faults.lose_downlink(i):
            return
        self._after_latency(self._transmit, i, data)

    def _transmit(self, i: int, data: bytes) -> None:
        endpoint = self.endpoints[i]
        if endpoint.closed or self.faults.killed[i]:
            return
        try:
            endpoint.sendto(data, self.partners[i])
            self.traffic.datagrams_out += 1
        except OSError:
            self.traffic.socket_errors += 1

    # ------------------------------------------------------------ receiving
    def received(self, i: int, data: bytes, sender: Address) -> None:
        """A datagram read from vehicle i's socket: lost, delayed, or delivered."""
        if self.faults.lose_uplink(i):
            return
        self._after_latency(self._arrive, i, data, sender)

    def _arrive(self, i: int, data: bytes, sender: Address) -> None:
        if self.faults.killed[i]:
            return
        self.traffic.datagrams_in += 1
        self._deliver(i, data, sender)

    # ------------------------------------------------------------ latency
    def _after_latency(self, then: Callable[..., None], *args: Any) -> None:
        """Call ``then(*args)`` once the plan's latency of simulated time has passed.

        Latency is vehicle time, like every fault: a host that lags slows simulated time,
        and the datagram waits for the clock, not for the wall."""
        latency = self.faults.plan.latency
        if latency <= 0:
            then(*args)
            return
        if self._sim_now is None:
            asyncio.get_running_loop().call_later(latency / self.speed, then, *args)
            return
        self._wait_until(self._sim_now() + latency, then, args)

    def _wait_until(self, due: float, then: Callable[..., None], args: tuple[Any, ...]) -> None:
        assert self._sim_now is not None
        remaining = due - self._sim_now()
        if remaining <= 0:
            then(*args)
            return
        wall = max(remaining / self.speed, MIN_LATENCY_RECHECK)
        asyncio.get_running_loop().call_later(wall, self._wait_until, due, then, args)

    def _socket_error(self) -> None:
        self.traffic.socket_errors += 1
