"""Passive mode on real loopback sockets: what a watching swarm puts on the wire.

Each vehicle is a scripted peer that streams PX4-like telemetry to the swarm's udpin
port (as PX4 SITL sends to 14540 + i) and records everything the swarm sends back. The
swarm's clock runs ten times faster than the wall, so several vehicle seconds (several
heartbeat periods) pass in well under a second; every wait is on a condition.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.clock import VehicleClock
from swarm_ctl.mavlink import commands
from swarm_ctl.mavlink.links import parse_link
from swarm_ctl.mavlink.swarm import PassiveError, Swarm
from tests.mavlink.conftest import HOME, ScriptedPeer, free_udp_port, open_peer, px4_heartbeat

SPEED = 10.0
WATCHED = 5.0  # vehicle seconds: five heartbeat periods


@dataclass
class Rig:
    swarm: Swarm
    peers: list[ScriptedPeer]

    def drain_into(self, got: list[Any]) -> list[Any]:
        """``got`` plus what the peers have received since, drained from their queues."""
        for peer in self.peers:
            while not peer.received.empty():
                got.append(peer.received.get_nowait())
        return got

    def sent_to_peers(self) -> list[Any]:
        return self.drain_into([])


async def _telemetry(peer: ScriptedPeer, port: int) -> None:
    """HEARTBEAT and LOCAL_POSITION_NED every 20 ms wall, to the swarm's port."""
    addr = ("127.0.0.1", port)
    while True:
        peer.send(px4_heartbeat(), addr)
        peer.send(mavlink2.MAVLink_local_position_ned_message(0, 1.0, 2.0, -3.0, 0, 0, 0), addr)
        await asyncio.sleep(0.02)


async def until(cond: Callable[[], bool], timeout: float = 10.0) -> None:
    async with asyncio.timeout(timeout):
        while not cond():
            await asyncio.sleep(0.005)


@contextlib.asynccontextmanager
async def rig(**open_args: bool) -> AsyncIterator[Rig]:
    """Two vehicles streaming telemetry to a swarm opened with ``open_args``."""
    ports = [free_udp_port() for _ in range(2)]
    links = [parse_link(f"udpin://127.0.0.1:{p}") for p in ports]
    swarm = Swarm([11, 12], [1, 2], links, HOME, VehicleClock(SPEED), 20.0)
    await swarm.open(**open_args)
    peers = [await open_peer(system_id=k + 1) for k in range(2)]
    tasks = [asyncio.create_task(_telemetry(p, port)) for p, port in zip(peers, ports, strict=True)]
    try:
        yield Rig(swarm, peers)
    finally:
        for task in tasks:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        await swarm.close()
        for peer in peers:
            assert peer.transport is not None
            peer.transport.close()


def heard_for(swarm: Swarm, seconds: float) -> Callable[[], bool]:
    """``seconds`` of vehicle time have passed and every vehicle is being heard."""
    return lambda: swarm.clock.now() >= seconds and bool((swarm.fleet.received > 10).all())


async def test_passive_sends_only_gcs_heartbeats() -> None:
    async with rig(passive=True) as r:
        await until(heard_for(r.swarm, WATCHED))
        sent = sum(c.sent for c in r.swarm.conns)
        assert sent >= 2 * (WATCHED - 1)  # about one heartbeat a vehicle second, each
        got: list[Any] = []
        await until(lambda: len(r.drain_into(got)) >= sent)  # all of it has arrived
        assert {m.get_type() for m in got} == {"HEARTBEAT"}
        assert {m.type for m in got} == {mavlink2.MAV_TYPE_GCS}
        assert np.allclose(r.swarm.fleet.local[:, :2], [[1.0, 2.0]] * 2)  # telemetry folded


async def test_silent_sends_nothing_at_all() -> None:
    async with rig(passive=True, heartbeat=False) as r:
        await until(heard_for(r.swarm, WATCHED))
        assert [(c.sent, c.unsent) for c in r.swarm.conns] == [(0, 0), (0, 0)]  # not even tried
        assert r.sent_to_peers() == []
        assert (r.swarm.fleet.heard_system_id == [1, 2]).all()


async def test_an_active_swarm_is_seen_sending_more_than_heartbeats() -> None:
    """The contrast that shows the peers would see anything else: TIMESYNC at 1 Hz."""
    async with rig() as r:
        await until(heard_for(r.swarm, 2.0))
        await r.peers[0].next("TIMESYNC")


@pytest.mark.parametrize("heartbeat", [True, False])
async def test_passive_refuses_setpoints_commands_and_parameters(heartbeat: bool) -> None:
    async with rig(passive=True, heartbeat=heartbeat) as r:
        await until(heard_for(r.swarm, 0.5))
        everyone = np.ones(2, bool)
        with pytest.raises(PassiveError, match="cannot publish setpoints: the swarm is passive"):
            r.swarm.publish(np.zeros((2, 2)), np.zeros(2), everyone)
        with pytest.raises(PassiveError, match="cannot stream setpoints"):
            r.swarm.start_streaming(everyone)
        assert not r.swarm.streaming.any()
        conn = r.swarm.conns[0]
        sent = conn.sent
        arm = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
        with pytest.raises(PassiveError, match=f"link {conn.link} is passive.*COMMAND_LONG"):
            await commands.command_long(
                conn, r.swarm.fleet, r.swarm.acks, r.swarm.clock, arm, (1.0,)
            )
        with pytest.raises(PassiveError, match="refusing PARAM_REQUEST_READ"):
            conn.send(mavlink2.MAVLink_param_request_read_message(1, 1, b"NAV_DLL_ACT", -1))
        with pytest.raises(PassiveError, match="refusing HEARTBEAT"):
            conn.send(px4_heartbeat())  # only *the GCS* heartbeat may pass
        assert conn.sent == sent  # nothing of it reached the wire


async def test_a_link_that_cannot_be_opened_is_named_and_the_others_are_closed() -> None:
    taken = free_udp_port()
    first = free_udp_port()
    links = [parse_link(f"udpin://127.0.0.1:{first}"), parse_link(f"udpin://127.0.0.1:{taken}")]
    swarm = Swarm([11, 12], [1, 2], links, HOME, VehicleClock(), 20.0)
    blocker = await open_peer(taken)
    try:
        with pytest.raises(OSError, match=rf"link udpin://127.0.0.1:{taken} \(vehicle 12\)"):
            await swarm.open(passive=True)
        again = await open_peer(first)  # the first link was closed again: its port is free
        assert again.transport is not None
        again.transport.close()
    finally:
        assert blocker.transport is not None
        blocker.transport.close()


async def test_a_reading_swarm_asks_but_changes_nothing() -> None:
    """``check``'s swarm: parameter reads and message requests reach the vehicle; arming,
    a mode, a PARAM_SET and setpoints cannot leave."""
    async with rig(passive=True, reads=True) as r:
        await until(heard_for(r.swarm, 0.5))
        conn = r.swarm.conns[0]
        read = mavlink2.MAVLink_param_request_read_message(1, 1, b"NAV_DLL_ACT", -1)
        request = mavlink2.MAVLink_command_long_message(
            1, 1, mavlink2.MAV_CMD_REQUEST_MESSAGE, 0, mavlink2.MAVLINK_MSG_ID_HOME_POSITION,
            0, 0, 0, 0, 0, 0,
        )  # fmt: skip
        assert conn.send(read) and conn.send(request)
        assert (await r.peers[0].next("PARAM_REQUEST_READ")).param_id == "NAV_DLL_ACT"
        assert (await r.peers[0].next("COMMAND_LONG")).command == mavlink2.MAV_CMD_REQUEST_MESSAGE
        sent = conn.sent
        for command, params in (
            (mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,)),
            (mavlink2.MAV_CMD_DO_SET_MODE, commands.set_mode_params("OFFBOARD")),
        ):
            with pytest.raises(PassiveError, match=r"and questions .*refusing COMMAND_LONG"):
                await commands.command_long(
                    conn, r.swarm.fleet, r.swarm.acks, r.swarm.clock, command, params
                )
        param_set = mavlink2.MAVLink_param_set_message(1, 1, b"NAV_DLL_ACT", 0.0, 6)
        with pytest.raises(PassiveError, match="refusing PARAM_SET"):
            conn.send(param_set)
        with pytest.raises(PassiveError, match="cannot stream setpoints"):
            r.swarm.start_streaming(np.ones(2, bool))
        assert conn.sent == sent
