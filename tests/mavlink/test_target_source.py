"""A followed target (swarm_ctl.mavlink.target_source): another system's position on a
link, in the mission frame, taken out of a vehicles' shared link before it could count
as a stranger, on real loopback sockets."""

from __future__ import annotations

import asyncio
import socket

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sitl_stub import Stub, StubConfig
from swarm_ctl.clock import VehicleClock
from swarm_ctl.flight import bringup
from swarm_ctl.mavlink.geo import MapProjection
from swarm_ctl.mavlink.links import parse_link
from swarm_ctl.mavlink.swarm import Swarm
from swarm_ctl.mavlink.target_source import FollowedTarget
from tests.mavlink.conftest import HOME, free_udp_port
from tests.mavlink.test_shared_link import until


def _global(mav: mavlink2.MAVLink, lat: float, lon: float, vn: float, ve: float) -> bytes:
    msg = mavlink2.MAVLink_global_position_int_message(
        0, round(lat * 1e7), round(lon * 1e7), 0, 0, int(vn * 100), int(ve * 100), 0, 0
    )
    return bytes(msg.pack(mav))


def test_positions_in_the_mission_frame_and_a_silent_source_is_lost() -> None:
    target = FollowedTarget(42, HOME[:2])
    assert target.state(0.0, 1.5) is None  # never heard
    lat, lon = MapProjection(*HOME[:2]).reproject(30.0, 120.0)  # north 30, east 120
    mav = mavlink2.MAVLink(None, srcSystem=42)
    msg = mav.decode(bytearray(_global(mav, lat, lon, 1.0, 2.0)))
    target.apply(msg, 10.0)
    state = target.state(10.0, 1.5)
    assert state is not None
    np.testing.assert_allclose(state.position, (120.0, 30.0), atol=0.02)  # x east, y north
    assert state.velocity.tolist() == [2.0, 1.0]
    ahead = target.state(10.5, 1.5)
    assert ahead is not None
    np.testing.assert_allclose(ahead.position, (121.0, 30.5), atol=0.02)
    assert target.state(11.6, 1.5) is None  # silent for longer than the timeout
    other = mavlink2.MAVLink(None, srcSystem=7)
    target.apply(other.decode(bytearray(_global(other, 0.0, 0.0, 0, 0))), 12.0)
    assert target.messages == 1  # another system's report is not the target's
    local = mavlink2.MAVLink_local_position_ned_message(0, 5.0, 6.0, -2.0, 0.5, 0.25, 0.0)
    local.pack(mav)
    target.apply(local, 12.5)  # no global for 2.5 s: the local frame counts
    state = target.state(12.5, 1.5)
    assert state is not None and state.position.tolist() == [6.0, 5.0]


async def test_a_target_on_the_vehicles_shared_link_is_no_stranger() -> None:
    port = free_udp_port()
    link = parse_link(f"udpin://127.0.0.1:{port}")
    async with Stub(StubConfig(vehicles=2, shared_port=port, speed=2.0)):
        swarm = Swarm([1, 2], [1, 2], [link, link], HOME, VehicleClock(2.0), 20.0)
        target = swarm.follow(link, 42)
        with pytest.raises(ValueError, match="is a vehicle"):
            swarm.follow(link, 2)
        await swarm.open()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            await asyncio.gather(*(bringup.connect(swarm, i, 10.0) for i in range(2)))
            lat, lon = MapProjection(*HOME[:2]).reproject(-10.0, 50.0)
            mav = mavlink2.MAVLink(None, srcSystem=42)
            sock.sendto(_global(mav, lat, lon, 0.0, 3.0), ("127.0.0.1", port))
            await until(lambda: target.messages > 0)
            state = target.state(swarm.clock.now(), 1.5)
            assert state is not None
            np.testing.assert_allclose(state.position, (50.0, -10.0), atol=0.5)
            assert swarm.stranger_reports() == []  # listened to, not an unknown system
            assert all(42 not in e.strangers for e in swarm.endpoints)
            assert swarm.fleet.n == 2
        finally:
            sock.close()
            await swarm.close()
