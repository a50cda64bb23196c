"""Shared helpers for the stub tests: free ports, an in-process stub, a raw pymavlink GCS,
the commands most tests send, and hand-derived frame references."""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import AsyncIterator, Callable
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl_stub import Stub, StubConfig
from sitl_stub.modes import Mode, decode_custom_mode
from sitl_stub.wire import parse_datagram
from tests.ports import free_base_port

GCS_SYSID = 255
GCS_COMPID = 190

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
TEMP_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
FAILED = mavlink.MAV_RESULT_FAILED
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF
LAND = mavlink.MAV_CMD_NAV_LAND
RTL = mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH
NAN = float("nan")
VEL_MASK = 0x9C7  # MAVSDK set_velocity_ned

# Hand-derived frame references, from spherical trigonometry rather than either
# implementation (the derivation: tests/mavlink/test_frames.py): H the mission home at PX4
# SITL's default position, O 5 km due east of H, P 5 km north of O along O's meridian.
EARTH_RADIUS = 6_371_000.0
HOME = (47.397742, 8.545594, 488.0)
D = 5000.0  # m, H to O and O to P
_PHI_H = math.radians(HOME[0])
_ARC = D / EARTH_RADIUS
O_LAT = math.degrees(math.asin(math.sin(_PHI_H) * math.cos(_ARC)))
O_LON = HOME[1] + math.degrees(math.atan(math.tan(_ARC) / math.cos(_PHI_H)))
EPS = math.atan(math.sin(_ARC) * math.tan(_PHI_H))  # meridian convergence between H and O


def _mission_north_east(lat: float, lon: float) -> tuple[float, float]:
    """North, east of a point around HOME, by haversine distance and initial bearing
    (the azimuthal equidistant projection puts it at exactly that distance and bearing)."""
    lat1, lat2 = math.radians(HOME[0]), math.radians(lat)
    d_lon = math.radians(lon - HOME[1])
    haversine = (
        math.sin((lat2 - lat1) / 2) ** 2
        + math.cos(lat1) * math.cos(lat2) * math.sin(d_lon / 2) ** 2
    )
    bearing = math.atan2(
        math.sin(d_lon) * math.cos(lat2),
        math.cos(lat1) * math.sin(lat2) - math.sin(lat1) * math.cos(lat2) * math.cos(d_lon),
    )
    distance = 2 * EARTH_RADIUS * math.asin(math.sqrt(haversine))
    return distance * math.cos(bearing), distance * math.sin(bearing)


P_MISSION = _mission_north_east(O_LAT + math.degrees(_ARC), O_LON)


@pytest.fixture
def base_port() -> int:
    return free_base_port(8)


@pytest.fixture
def link_ports() -> tuple[int, int]:
    """A free API base port block (three vehicles) and, after it, a free port for the
    ground-station link."""
    base = free_base_port(4)
    return base, base + 3


class Gcs(asyncio.DatagramProtocol):
    """A minimal ground station on one vehicle's port: raw pymavlink, no MAVSDK.

    It collects every decoded message with the wall time it arrived, the address it came
    from (``_addr``: several vehicles may share one ground-station port) and its sequence
    number (``_seq``); tests poll with deadlines (``wait_for``) rather than sleeping.
    """

    def __init__(self) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self.messages: list[Any] = []
        self.datagrams: list[bytes] = []
        self.peer: tuple[str, int] | None = None
        self.transport: asyncio.DatagramTransport | None = None
        self._event = asyncio.Event()
        self._hb_task: asyncio.Task[None] | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.peer = addr
        self.datagrams.append(data)
        for inc in parse_datagram(data):
            inc.msg._src = (inc.src_sys, inc.src_comp)
            inc.msg._wall = time.monotonic()
            inc.msg._addr = addr
            inc.msg._seq = inc.raw[4] if inc.raw[0] == mavlink.PROTOCOL_MARKER_V2 else inc.raw[2]
            self.messages.append(inc.msg)
        self._event.set()

    def send(self, msg: Any) -> None:
        assert self.transport is not None and self.peer is not None, "no vehicle heard yet"
        self.transport.sendto(msg.pack(self.mav), self.peer)

    def send_to(self, msg: Any, addr: tuple[str, int]) -> None:
        """Send to one vehicle of several on this port."""
        assert self.transport is not None
        self.transport.sendto(msg.pack(self.mav), addr)

    def send_raw(self, data: bytes) -> None:
        assert self.transport is not None and self.peer is not None
        self.transport.sendto(data, self.peer)

    async def wait_for(
        self, pred: Callable[[Any], bool], timeout: float = 5.0, since: int = 0
    ) -> Any:
        """First message (from index ``since``) matching pred, waiting up to timeout."""
        deadline = time.monotonic() + timeout
        i = since
        while True:
            while i < len(self.messages):
                m = self.messages[i]
                i += 1
                if pred(m):
                    return m
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError("timed out waiting for a matching message")
            self._event.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._event.wait(), timeout=min(left, 0.2))

    async def wait_type(self, kind: str, timeout: float = 5.0, since: int = 0) -> Any:
        return await self.wait_for(lambda m: m.get_type() == kind, timeout, since)

    def mark(self) -> int:
        """Index to pass as ``since`` to see only messages from now on."""
        return len(self.messages)

    # --- protocol helpers ----------------------------------------------------------
    def heartbeat(self) -> None:
        self.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))

    def start_heartbeats(self, period: float = 0.2) -> None:
        """Heartbeat now and every ``period`` wall seconds, as a GCS does."""
        self.heartbeat()

        async def beat() -> None:
            while True:
                if self.peer is not None:
                    self.heartbeat()
                await asyncio.sleep(period)

        self._hb_task = asyncio.create_task(beat())

    def stop_heartbeats(self) -> None:
        if self._hb_task is not None:
            self._hb_task.cancel()

    async def command(
        self,
        command: int,
        *params: float,
        target: tuple[int, int] = (1, 1),
        timeout: float = 5.0,
    ) -> Any:
        """COMMAND_LONG and its COMMAND_ACK."""
        p = [*params, *([0.0] * (7 - len(params)))]
        since = self.mark()
        self.send(mavlink.MAVLink_command_long_message(target[0], target[1], command, 0, *p))
        return await self.wait_for(
            lambda m: m.get_type() == "COMMAND_ACK" and m.command == command, timeout, since
        )

    def setpoint(
        self,
        mask: int,
        frame: int = 1,
        pos: tuple[float, float, float] = (0.0, 0.0, 0.0),
        vel: tuple[float, float, float] = (0.0, 0.0, 0.0),
        acc: tuple[float, float, float] = (0.0, 0.0, 0.0),
        yaw: float = 0.0,
        target: tuple[int, int] = (1, 1),
    ) -> None:
        self.send(
            mavlink.MAVLink_set_position_target_local_ned_message(
                0, target[0], target[1], frame, mask, *pos, *vel, *acc, yaw, 0.0
            )
        )

    async def heartbeat_from_vehicle(
        self, pred: Callable[[Any], bool], timeout: float = 5.0, since: int | None = None
    ) -> Any:
        """The next HEARTBEAT (from now, or from ``since``) that satisfies pred."""
        start = self.mark() if since is None else since
        return await self.wait_for(
            lambda m: m.get_type() == "HEARTBEAT" and pred(m), timeout, start
        )

    def close(self) -> None:
        self.stop_heartbeats()
        if self.transport is not None:
            self.transport.close()


async def open_gcs(port: int) -> Gcs:
    """A Gcs listening on ``port`` (udpin), waiting for the vehicle to talk first."""
    loop = asyncio.get_running_loop()
    _, proto = await loop.create_datagram_endpoint(Gcs, local_addr=("127.0.0.1", port))
    await proto.wait_type("HEARTBEAT", timeout=5.0)
    return proto


@pytest.fixture
async def stub_and_gcs(base_port: int) -> AsyncIterator[tuple[Stub, Gcs]]:
    """One vehicle at speed 4 and a GCS that sends heartbeats."""
    async with Stub(StubConfig(vehicles=1, base_port=base_port, speed=4.0, seed=1)) as stub:
        gcs = await open_gcs(base_port)
        gcs.start_heartbeats()
        try:
            yield stub, gcs
        finally:
            gcs.close()


async def stream_until(
    gcs: Gcs, send: Callable[[], None], pred: Callable[[], bool], timeout: float = 10.0
) -> None:
    """Keep a setpoint stream going (every 50 ms wall, as a controller would) until pred."""
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError("condition not reached while streaming")
        send()
        await asyncio.sleep(0.05)


async def until(pred: Callable[[], bool], timeout: float = 10.0) -> None:
    """Poll a ground-truth condition with a deadline."""
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError("condition not reached in time")
        await asyncio.sleep(0.02)


def isclose(a: float, b: float, tol: float) -> bool:
    return math.isfinite(a) and abs(a - b) <= tol


def mode_of(hb: object) -> Mode | None:
    return decode_custom_mode(hb.custom_mode)  # type: ignore[attr-defined]


async def set_mode_acks(gcs: Gcs, main: int, sub: int, base: int = 1) -> list[int]:
    """DO_SET_MODE's two COMMAND_ACK results, as PX4 sends them: ACCEPTED first whatever
    happens, then the commander's (docs/px4-conformance.md)."""
    since = gcs.mark()
    gcs.send(mavlink.MAVLink_command_long_message(1, 1, SET_MODE, 0, base, main, sub, 0, 0, 0, 0))

    def acks() -> list[int]:
        return [
            m.result
            for m in gcs.messages[since:]
            if m.get_type() == "COMMAND_ACK" and m.command == SET_MODE
        ]

    await gcs.wait_for(lambda m: len(acks()) >= 2, since=since)
    return acks()


async def set_mode(gcs: Gcs, mode: Mode) -> int:
    """DO_SET_MODE to ``mode``: the commander's result (PX4's second ACK)."""
    main, sub = mode.value
    first, result = await set_mode_acks(gcs, int(main), int(sub))
    assert first == ACCEPTED
    return result


async def take_off(stub: Stub, gcs: Gcs) -> None:
    assert (await gcs.command(ARM, 1)).result == ACCEPTED
    assert (await gcs.command(TAKEOFF, 0, 0, 0, 0, 0, 0, NAN)).result == ACCEPTED
    await until(lambda: stub.vehicles[0].mode == Mode.LOITER and stub.vehicles[0].in_air)
