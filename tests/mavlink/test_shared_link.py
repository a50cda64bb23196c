"""Several vehicles on one link, on real loopback sockets: told apart by system id, each
answered at its own address, an unknown system id reported and never flown.

Two wirings of a shared udpin port. The stub's vehicles each send from their own socket
to the one port (``--shared-port``, as PX4 SITL's instances past 9 send to 14549); a
router puts several vehicles behind one address (``BroadcastRouter``, which fans every
datagram from the ground station out to all of them, the harshest router there is).
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sitl_stub import Stub, StubConfig
from swarm_ctl.clock import VehicleClock
from swarm_ctl.flight import bringup
from swarm_ctl.mavlink import commands, param_protocol
from swarm_ctl.mavlink.links import Link, parse_link
from swarm_ctl.mavlink.swarm import STRANGER_REPORT_PERIOD, Swarm
from tests.mavlink.conftest import HOME, ScriptedPeer, free_udp_port, open_peer, px4_heartbeat

IDS = [1, 2, 3]


async def until(cond: Callable[[], bool], timeout: float = 10.0) -> None:
    async with asyncio.timeout(timeout):
        while not cond():
            await asyncio.sleep(0.005)


def shared(port: int, n: int) -> list[Link]:
    return [parse_link(f"udpin://127.0.0.1:{port}")] * n


@contextlib.asynccontextmanager
async def stub_on_one_port(n: int = 3, **config: Any) -> AsyncIterator[tuple[Stub, Swarm]]:
    """``n`` stub vehicles sending to one port, and a swarm listening there."""
    port = free_udp_port()
    ids = list(range(1, n + 1))
    async with Stub(StubConfig(vehicles=n, shared_port=port, speed=2.0, **config)) as stub:
        swarm = Swarm(ids, ids, shared(port, n), HOME, VehicleClock(2.0), 20.0)
        await swarm.open()
        try:
            await asyncio.gather(*(bringup.connect(swarm, i, 10.0) for i in range(n)))
            yield stub, swarm
        finally:
            await swarm.close()


async def located(swarm: Swarm, i: int) -> None:
    """Vehicle ``i`` answered on its link and its position is known in the mission frame."""
    await bringup.connect(swarm, i, 10.0)
    await bringup.request_state(swarm, i)
    assert await bringup.until(swarm, lambda: bool(swarm.fleet.located[i]), 10.0)


async def test_one_socket_serves_every_vehicle_of_the_link() -> None:
    """One endpoint for the link; each vehicle's telemetry lands in its own row, and
    each is answered at the address its datagrams come from (its own stub socket)."""
    async with stub_on_one_port() as (stub, swarm):
        assert len(swarm.endpoints) == 1 and swarm.endpoints[0].shared
        assert [c.peer for c in swarm.conns] == [f"127.0.0.1:{p}" for p in stub.local_ports]
        await asyncio.gather(*(located(swarm, i) for i in range(3)))
        truth = stub.truth()["vehicles"]
        # within the 1e-7° (~1 cm) resolution of the origin's latitude and longitude
        truth_en = [v["position"][:2] for v in truth]
        assert np.allclose(swarm.fleet.pos, truth_en, atol=0.01), (swarm.fleet.pos, truth_en)
        assert not swarm.stranger_reports()
        port = swarm.conns[0].link.port
        assert {v["target_port"] for v in truth} == {port}
        assert all(v["partner"][1] == port for v in truth)  # each latched the one socket


async def test_a_command_and_a_parameter_reach_only_their_vehicle() -> None:
    """PARAM_SET and COMMAND_LONG to vehicle 2 name it in target_system and go to its
    address; its PARAM_VALUE and COMMAND_ACK come back to the waiting request, and the
    other vehicles of the link are untouched."""
    async with stub_on_one_port() as (stub, swarm):
        conn = swarm.conns[1]
        await param_protocol.set_param(conn, swarm.params, 2, "MPC_XY_VEL_MAX", 7.5)
        assert [v.params["MPC_XY_VEL_MAX"] for v in stub.vehicles] == [12.0, 7.5, 12.0]
        # the swarm's GCS heartbeat (1 Hz) has reached it: PX4 arms only then
        await until(lambda: stub.vehicles[1].commander.inputs.gcs_connected(stub.sim_time))
        await commands.command_long(
            conn,
            swarm.fleet,
            swarm.acks,
            swarm.clock,
            mavlink2.MAV_CMD_COMPONENT_ARM_DISARM,
            (1.0,),
        )
        await until(lambda: bool(swarm.fleet.armed[1]))
        assert [v.armed for v in stub.vehicles] == [False, True, False]
        assert list(swarm.fleet.armed) == [False, True, False]


async def test_setpoints_stream_to_the_streaming_vehicle_only() -> None:
    """Vehicle 3's setpoint stream reaches vehicle 3 (its offboard proof of life), and
    no other vehicle of the link ever receives one, not even to drop it."""
    async with stub_on_one_port() as (stub, swarm):
        swarm.start_streaming(np.array([False, False, True]))
        await until(
            lambda: swarm.setpoints_sent > 20 and stub.vehicles[2].offboard_signal(stub.sim_time)
        )
        assert [v.last_setpoint == -np.inf for v in stub.vehicles] == [True, True, False]
        assert [v.setpoints_dropped for v in stub.vehicles] == [0, 0, 0]


class BroadcastRouter(asyncio.DatagramProtocol):
    """A router with one address toward the ground station: every datagram from a
    vehicle goes to ``gcs``; every datagram from the ground station goes to every
    vehicle it has heard (so each vehicle must pick its own by target_system)."""

    def __init__(self, gcs: tuple[str, int]) -> None:
        self.gcs = gcs
        self.vehicles: list[tuple[str, int]] = []
        self.from_gcs: list[bytes] = []
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        assert self.transport is not None
        sender = (str(addr[0]), int(addr[1]))
        if sender == self.gcs:
            self.from_gcs.append(data)
            for vehicle in self.vehicles:
                self.transport.sendto(data, vehicle)
            return
        if sender not in self.vehicles:
            self.vehicles.append(sender)
        self.transport.sendto(data, self.gcs)


async def test_vehicles_behind_one_router_address() -> None:
    """Three vehicles behind a router: one reply address for all of them, the GCS
    heartbeat sent once per period to it (not once per vehicle), and a parameter set
    through it changes only the vehicle it names."""
    gcs_port = free_udp_port()
    loop = asyncio.get_running_loop()
    transport, router = await loop.create_datagram_endpoint(
        lambda: BroadcastRouter(("127.0.0.1", gcs_port)), local_addr=("127.0.0.1", 0)
    )
    router_port = transport.get_extra_info("sockname")[1]
    try:
        async with Stub(StubConfig(vehicles=3, shared_port=router_port, speed=2.0)) as stub:
            swarm = Swarm(IDS, IDS, shared(gcs_port, 3), HOME, VehicleClock(2.0), 20.0)
            await swarm.open()
            try:
                await asyncio.gather(*(bringup.connect(swarm, i, 10.0) for i in range(3)))
                assert swarm.endpoints[0].destinations == [("127.0.0.1", router_port)]
                t0, sent0 = swarm.clock.now(), len(router.from_gcs)
                await until(lambda: swarm.clock.now() > t0 + 4.0)
                # heartbeat + TIMESYNC once a second each, through the one address
                per_second = (len(router.from_gcs) - sent0) / (swarm.clock.now() - t0)
                assert per_second < 2 * 1.5
                await param_protocol.set_param(
                    swarm.conns[2], swarm.params, 3, "MPC_ACC_HOR_MAX", 3.25
                )
                assert [v.params["MPC_ACC_HOR_MAX"] for v in stub.vehicles] == [5.0, 5.0, 3.25]
                # every vehicle gets vehicle 3's setpoints; target_system keeps them its own
                swarm.start_streaming(np.array([False, False, True]))
                await until(lambda: min(v.setpoints_dropped for v in stub.vehicles[:2]) > 5)
                assert [v.last_setpoint == -np.inf for v in stub.vehicles] == [True, True, False]
                assert stub.vehicles[2].setpoints_dropped == 0
            finally:
                await swarm.close()
    finally:
        transport.close()


async def _stream(peer: ScriptedPeer, port: int, x: float) -> None:
    """PX4-like HEARTBEAT and LOCAL_POSITION_NED (at x) every 20 ms wall."""
    addr = ("127.0.0.1", port)
    while True:
        peer.send(px4_heartbeat(), addr)
        peer.send(mavlink2.MAVLink_local_position_ned_message(0, x, 0.0, -3.0, 0, 0, 0), addr)
        await asyncio.sleep(0.02)


async def test_an_unknown_system_id_is_reported_not_flown() -> None:
    """System 42 talks on a link that carries 1 and 2: it is reported once when first
    heard and then at most once a period (never per datagram), its telemetry reaches
    no vehicle's row, and nothing is ever sent to it, not even the GCS heartbeat."""
    port = free_udp_port()
    clock = VehicleClock(10.0)
    swarm = Swarm([11, 12], [1, 2], shared(port, 2), HOME, clock, 20.0)
    await swarm.open()
    peers = [await open_peer(system_id=s) for s in (1, 2, 42)]
    xs = (1.0, 2.0, 99.0)
    tasks = [asyncio.create_task(_stream(p, port, x)) for p, x in zip(peers, xs, strict=True)]
    reports: list[dict[str, Any]] = []
    try:
        end = 2.5 * STRANGER_REPORT_PERIOD
        while clock.now() < end:
            reports += swarm.stranger_reports()
            await asyncio.sleep(0.01)
        intruder = [s for s in swarm.strangers(0) if s.system_id == 42]
        assert intruder and intruder[0].messages > 50  # it did keep talking
        assert [r["system_id"] for r in reports] == [42] * len(reports)
        assert [r["first"] for r in reports] == [True] + [False] * (len(reports) - 1)
        assert 2 <= len(reports) <= 1 + end / STRANGER_REPORT_PERIOD
        assert reports[0]["link"] == f"udpin://127.0.0.1:{port}"
        assert list(swarm.fleet.local[:, 0]) == [1.0, 2.0]  # 99 never folded anywhere
        assert (swarm.fleet.heard_system_id == [1, 2]).all()
        await peers[0].next("HEARTBEAT")  # the vehicles are answered ...
        await peers[1].next("TIMESYNC")
        assert peers[2].received.empty() and peers[2].addr is None  # ... the stranger never
    finally:
        for task in tasks:
            task.cancel()
        await swarm.close()
        for peer in peers:
            assert peer.transport is not None
            peer.transport.close()


async def test_a_companion_computer_does_not_move_the_vehicle_address() -> None:
    """Vehicle 2's companion computer (component 191) speaks first, from another
    socket: the vehicle is still answered where its autopilot is."""
    port = free_udp_port()
    swarm = Swarm([1, 2], [1, 2], shared(port, 2), HOME, VehicleClock(), 20.0)
    await swarm.open()
    companion = await open_peer(system_id=2)
    companion.mav.srcComponent = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER
    autopilot = await open_peer(system_id=2)
    try:
        companion.send(px4_heartbeat(), ("127.0.0.1", port))
        endpoint = swarm.endpoints[0]
        await until(lambda: endpoint.mav.total_packets_received >= 1)
        assert endpoint.reply == {} and endpoint.strangers == {}  # its vehicle's, not a stranger
        autopilot.send(px4_heartbeat(), ("127.0.0.1", port))
        await bringup.connect(swarm, 1, 5.0)
        assert autopilot.transport is not None
        own = autopilot.transport.get_extra_info("sockname")
        assert swarm.conns[1].peer == f"127.0.0.1:{own[1]}"
        await autopilot.next("HEARTBEAT")
    finally:
        await swarm.close()
        for peer in (companion, autopilot):
            assert peer.transport is not None
            peer.transport.close()


def test_two_vehicles_with_one_system_id_cannot_share_a_link() -> None:
    with pytest.raises(ValueError, match=r"vehicles 1 and 2 share link .* and system id 7"):
        Swarm([1, 2], [7, 7], shared(free_udp_port(), 2), HOME, VehicleClock(), 20.0)


async def test_a_shared_link_that_never_hears_a_vehicle_says_what_it_hears() -> None:
    """Bring-up names the system ids the link does hear: the usual wiring error."""
    port = free_udp_port()
    swarm = Swarm([1, 2], [1, 2], shared(port, 2), HOME, VehicleClock(10.0), 20.0)
    await swarm.open()
    stranger = await open_peer(system_id=5)
    try:
        stranger.send(px4_heartbeat(), ("127.0.0.1", port))
        with pytest.raises(
            bringup.BringUpError,
            match=r"no heartbeat from system 2 on shared link "
            r"udpin://127.0.0.1:\d+ within 2 s; it hears unknown system id\(s\) \[5\]",
        ):
            await bringup.connect(swarm, 1, 2.0)
    finally:
        await swarm.close()
        assert stranger.transport is not None
        stranger.transport.close()


def test_udp_buffer_grows_with_the_vehicles_on_a_socket() -> None:
    """A shared socket takes every vehicle's telemetry: its receive buffer asks for
    room for each, up to what the kernel allows (Linux: net.core.rmem_max, doubled
    for its bookkeeping)."""
    from swarm_ctl.mavlink.transport import UDP_RCVBUF, _udp_socket

    try:
        rmem_max = int(Path("/proc/sys/net/core/rmem_max").read_text())
    except OSError:
        pytest.skip("no /proc/sys/net/core/rmem_max: not Linux")
    socks = [_udp_socket("127.0.0.1", 0, vehicles=k) for k in (1, 4)]
    try:
        got = [s.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) for s in socks]
        assert got == [2 * min(k * UDP_RCVBUF, rmem_max) for k in (1, 4)]
    finally:
        for s in socks:
            s.close()
