"""Shared fixtures for the stub tests: free ports, an in-process stub, a raw pymavlink GCS."""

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
from sitl_stub.wire import parse_datagram
from tests.ports import free_base_port

GCS_SYSID = 255
GCS_COMPID = 190


@pytest.fixture
def base_port() -> int:
    return free_base_port(8)


class Gcs(asyncio.DatagramProtocol):
    """A minimal ground station on one vehicle's port: raw pymavlink, no MAVSDK.

    It collects every decoded message with the wall time it arrived; tests poll with
    deadlines (``wait_for``) rather than sleeping.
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
            self.messages.append(inc.msg)
        self._event.set()

    def send(self, msg: Any) -> None:
        assert self.transport is not None and self.peer is not None, "no vehicle heard yet"
        self.transport.sendto(msg.pack(self.mav), self.peer)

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
