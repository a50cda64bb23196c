"""One source per vehicle, without signing: a vehicle's system id speaking from a second
address is not believed, a position faster than a multicopter flies is not used, and an
ACK for somebody else's command is reported. Real loopback sockets throughout."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.clock import VehicleClock
from swarm_ctl.mavlink.gcs import GCS_COMPONENT_ID, GCS_SYSTEM_ID
from swarm_ctl.mavlink.links import parse_link
from swarm_ctl.mavlink.swarm import REPORT_PERIOD, Swarm
from tests.mavlink.conftest import HOME, ScriptedPeer, free_udp_port, open_peer, pack, vehicle_mav
from tests.mavlink.test_signing import heartbeat


async def until(cond: Callable[[], bool], timeout: float = 10.0) -> None:
    async with asyncio.timeout(timeout):
        while not cond():
            await asyncio.sleep(0.005)


def where(peer: ScriptedPeer) -> str:
    assert peer.transport is not None
    host, port = peer.transport.get_extra_info("sockname")[:2]
    return f"{host}:{port}"


def position(x: float, y: float = 0.0, vx: float = 0.0) -> Any:
    return mavlink2.MAVLink_local_position_ned_message(0, x, y, -15.0, vx, 0.0, 0.0)


async def test_a_forged_disarmed_heartbeat_from_another_port_is_not_believed() -> None:
    """The issue's finding: vehicle 1, armed, and one HEARTBEAT from another port
    claiming system 1 disarmed, plus positions 500 m away at 50 Hz. Nothing of it is
    folded in, nothing is sent there, and one ``spoof_suspected`` names both addresses,
    then at most one a period."""
    port = free_udp_port()
    clock = VehicleClock(50.0)
    swarm = Swarm([7], [1], [parse_link(f"udpin://127.0.0.1:{port}")], HOME, clock, 20.0)
    await swarm.open()
    vehicle, intruder = await open_peer(), await open_peer()
    to = ("127.0.0.1", port)
    try:
        vehicle.send(heartbeat(armed=True), to)
        vehicle.send(position(3.0), to)
        await until(lambda: bool(swarm.fleet.armed[0]) and swarm.fleet.local[0, 0] == 3.0)
        intruder.send(heartbeat(armed=False), to)
        for _ in range(20):
            intruder.send(position(500.0), to)
        spoofs = swarm.endpoints[0].spoofs
        await until(lambda: 1 in spoofs and spoofs[1].messages == 21)
        vehicle.send(position(3.5), to)
        await until(lambda: swarm.fleet.local[0, 0] == 3.5)  # the vehicle is still heard
        assert bool(swarm.fleet.armed[0]) and swarm.fleet.received[0] == 3
        (kind, fields), *more = swarm.security_reports()
        assert kind == "spoof_suspected" and not more
        assert fields == {
            "vehicle": 7,
            "link": f"udpin://127.0.0.1:{port}",
            "system_id": 1,
            "latched": where(vehicle),
            "address": where(intruder),
            "messages": 21,
            "first": True,
        }
        await vehicle.next("HEARTBEAT")  # the GCS heartbeat goes to the vehicle...
        assert intruder.received.empty()  # ...and never to the intruder
        intruder.send(heartbeat(armed=False), to)
        await until(lambda: spoofs[1].messages == 22)
        assert swarm.security_reports() == []
        since = clock.now()
        await until(lambda: clock.now() - since >= REPORT_PERIOD)
        ((kind, fields),) = swarm.security_reports()
        assert kind == "spoof_suspected" and fields["messages"] == 22 and not fields["first"]
    finally:
        await swarm.close()
        for peer in (vehicle, intruder):
            assert peer.transport is not None
            peer.transport.close()


async def test_vehicles_behind_one_router_address_share_it_and_a_spoof_is_still_caught() -> None:
    """Three vehicles whose datagrams all come from one address (a router) are each
    latched to it and folded in; system 2 from another address is a spoof and system
    2's state stays what the router brought."""
    port = free_udp_port()
    ids = [1, 2, 3]
    links = [parse_link(f"udpin://127.0.0.1:{port}")] * 3
    swarm = Swarm(ids, ids, links, HOME, VehicleClock(), 20.0)
    await swarm.open()
    router, intruder = await open_peer(), await open_peer()
    assert router.transport is not None
    mavs = {system_id: vehicle_mav(system_id) for system_id in ids}
    to = ("127.0.0.1", port)
    try:
        for system_id, mav in mavs.items():
            router.transport.sendto(pack(mav, heartbeat(armed=True)), to)
            router.transport.sendto(pack(mav, position(float(system_id))), to)
        await until(lambda: bool(swarm.fleet.armed.all()))
        endpoint = swarm.endpoints[0]
        assert set(endpoint.sources.values()) == {
            tuple(router.transport.get_extra_info("sockname")[:2])
        }
        assert endpoint.destinations == [endpoint.sources[1]]  # one copy of what is for all
        intruder.mav = vehicle_mav(2)
        intruder.send(heartbeat(armed=False), to)
        intruder.send(position(500.0), to)
        await until(lambda: 2 in endpoint.spoofs and endpoint.spoofs[2].messages == 2)
        assert list(swarm.fleet.armed) == [True, True, True]
        assert list(swarm.fleet.local[:, 0]) == [1.0, 2.0, 3.0]
        (kind, fields), *_ = swarm.security_reports()
        assert kind == "spoof_suspected" and fields["vehicle"] == 2
        assert fields["latched"] == where(router) and fields["address"] == where(intruder)
    finally:
        await swarm.close()
        for peer in (router, intruder):
            assert peer.transport is not None
            peer.transport.close()


async def test_an_ack_for_a_command_somebody_else_sent_is_reported() -> None:
    """A COMMAND_ACK addressed to another ground station, and one addressed to us that
    answers nothing we asked: each a ``foreign_ack`` naming the command, the result
    and whom the ACK was for."""
    port = free_udp_port()
    swarm = Swarm([4], [1], [parse_link(f"udpin://127.0.0.1:{port}")], HOME, VehicleClock(), 20.0)
    await swarm.open()
    vehicle = await open_peer()
    to = ("127.0.0.1", port)
    arm = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
    try:
        vehicle.send(heartbeat(armed=True), to)
        vehicle.send(mavlink2.MAVLink_command_ack_message(arm, 0, 0, 0, 254, 190), to)
        await until(lambda: swarm.foreign_acks[0].messages == 1)
        ((kind, fields),) = swarm.security_reports()
        assert (kind, fields) == (
            "foreign_ack",
            {
                "vehicle": 4,
                "command": arm,
                "result": 0,
                "to": [254, 190],
                "messages": 1,
                "first": True,
            },
        )
        land = mavlink2.MAV_CMD_NAV_LAND
        ack = mavlink2.MAVLink_command_ack_message(land, 0, 0, 0, GCS_SYSTEM_ID, GCS_COMPONENT_ID)
        vehicle.send(ack, to)
        await until(lambda: swarm.foreign_acks[0].messages == 2)
        assert swarm.foreign_acks[0].last["command"] == land
    finally:
        await swarm.close()
        assert vehicle.transport is not None
        vehicle.transport.close()


async def test_an_ack_to_our_own_request_is_not_foreign() -> None:
    """A late ACK of a retried command (the first try's answer, after the second's) is
    ours, not somebody else's."""
    swarm = Swarm([1], [1], [parse_link("udpin://127.0.0.1:9")], HOME, VehicleClock(), 20.0)
    arm = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
    ack = mavlink2.MAVLink_command_ack_message(arm, 0, 0, 0, GCS_SYSTEM_ID, GCS_COMPONENT_ID)
    ack.pack(vehicle_mav(1))  # gives it its sender
    swarm.acks.expect(0, arm)
    swarm._on_message(0, ack)
    swarm.acks.done(0, arm)
    swarm._on_message(0, ack)
    assert swarm.foreign_acks[0].messages == 0


def test_a_jump_faster_than_the_vehicle_flies_is_held_back() -> None:
    """500 m in 20 ms is not flying: the last good position stays and the sample is
    counted; a genuine sample in between keeps it that way (a forger interleaving with
    the vehicle never gets through), while a jump that persists on its own for
    JUMP_CONFIRM samples (an estimator reset) is taken."""
    from swarm_ctl.mavlink.fleet import JUMP_CONFIRM, FleetState

    fleet = FleetState(np.array([1]), HOME)
    fleet.bound_speed(8.0)
    assert fleet.plausible_speed == 16.0  # 2 × the mission's limit, above PX4's 12 m/s
    mav = vehicle_mav(1)

    def feed(msg: Any, t: float) -> None:
        fleet.apply(0, mav.decode(bytearray(pack(mav, msg))), t)

    t = 0.0
    feed(position(0.0), t)
    for k in range(50):  # forged samples interleaved with the real vehicle's, 50 Hz each
        t += 0.02
        feed(position(500.0), t)
        feed(position(0.25 * k), t)
    assert fleet.local[0, 0] == 0.25 * 49 and fleet.jumps_rejected[0] == 50
    assert fleet.jumps_accepted[0] == 0 and fleet.jump_last[0] == 500.0 - 0.25 * 48
    feed(position(5.0, vx=40.0), t + 0.02)  # a velocity no multicopter of the mission has
    assert fleet.jumps_rejected[0] == 51 and fleet.local_vel[0, 0] == 0.0
    t += 0.04
    for k in range(JUMP_CONFIRM):  # the estimator moved the vehicle 80 m: it stays there
        feed(position(85.0 + 0.25 * k), t + 0.02 * k)
    assert fleet.jumps_accepted[0] == 1 and fleet.local[0, 0] == 85.0 + 0.25 * (JUMP_CONFIRM - 1)
    assert fleet.jumps_rejected[0] == 51 + JUMP_CONFIRM - 1
    last = fleet.local[0, 0]
    feed(position(last + 114.5), t + 1.0)  # 114.5 m in 0.8 s: no
    assert fleet.local[0, 0] == last
    feed(position(last + 14.5), t + 2.0)  # 14.5 m in 1.8 s: yes
    assert fleet.local[0, 0] == last + 14.5


async def test_a_jump_from_the_vehicle_itself_is_reported_and_then_taken() -> None:
    """From the vehicle's own address (no spoof to catch): a position 500 m off is held
    back and reported (``implausible_position``); when the vehicle stays there for
    JUMP_CONFIRM samples it is taken, and that is reported at once."""
    from swarm_ctl.mavlink.fleet import JUMP_CONFIRM

    port = free_udp_port()
    swarm = Swarm([3], [1], [parse_link(f"udpin://127.0.0.1:{port}")], HOME, VehicleClock(), 20.0,
                  max_speed=8.0)  # fmt: skip
    await swarm.open()
    vehicle = await open_peer()
    to = ("127.0.0.1", port)
    try:
        vehicle.send(heartbeat(armed=True), to)
        vehicle.send(position(2.0), to)
        await until(lambda: swarm.fleet.local[0, 0] == 2.0)
        vehicle.send(position(502.0), to)
        await until(lambda: swarm.fleet.jumps_rejected[0] == 1)
        ((kind, fields),) = swarm.security_reports()
        assert (kind, fields) == (
            "implausible_position",
            {"vehicle": 3, "jump": 500.0, "speed_bound": 16.0, "rejected": 1, "accepted": 0,
             "first": True},
        )  # fmt: skip
        assert swarm.fleet.local[0, 0] == 2.0
        for k in range(1, JUMP_CONFIRM):
            vehicle.send(position(502.0 + 0.25 * k), to)
        await until(lambda: swarm.fleet.jumps_accepted[0] == 1)
        ((kind, fields),) = swarm.security_reports()  # at once, not a period later
        assert kind == "implausible_position" and fields["accepted"] == 1 and not fields["first"]
        assert swarm.fleet.local[0, 0] == 502.0 + 0.25 * (JUMP_CONFIRM - 1)
        assert swarm.security_reports() == []
    finally:
        await swarm.close()
        assert vehicle.transport is not None
        vehicle.transport.close()
