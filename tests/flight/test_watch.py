"""``watch``: passive monitoring of vehicles somebody else flies.

Against the bundled stub, started standalone as a subprocess: watch alone on the
vehicles' ports (silent, so the stub's own count of what it received is the proof), and
watch beside MAVSDK, which flies the vehicles and forwards their links to watch the way
a MAVLink router would. Each of the stub's links latches its first sender as its only
partner, so two ground stations on one API link need such a forwarder; a ground station
on the stub's ground-station link (PX4 SITL's 14550) needs none:
``tests/fly/test_fly_gcs_link.py`` watches a ``fly`` flight there.

On scripted vehicles (loopback sockets): what watch puts on the wire, a vehicle lost and
heard again, an unknown origin. Every wait is on a condition with a deadline.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import signal
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mavsdk.asyncio import ComponentType, Configuration, ForwardingOption, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.flight.embedded_stub import EmbeddedStub, StubOptions
from swarm_ctl.flight.operator import OperatorChannel
from swarm_ctl.flight.watch import FleetNotices, WatchOptions, watch, watch_links
from swarm_ctl.mavlink.fleet import FleetState
from swarm_ctl.mavlink.gcs import GCS_SYSTEM_ID
from swarm_ctl.mavlink.links import LinkError, parse_link
from swarm_ctl.mission import Mission, load_mission
from swarm_ctl.record.flight_log import EVENTS, TLOG
from tests.flight.conftest import (
    ROOT,
    VehicleState,
    Watched,
    fake_vehicles,
    heartbeat,
    line_formation,
    until,
    watching,
)
from tests.mavlink.conftest import free_udp_port, open_peer, over_the_wire, vehicle_mav
from tests.ports import free_base_port

SPEED = 5.0  # the stub's and watch's vehicle seconds per wall second
N = 3


def tlog_messages(tlog: Path) -> list[Any]:
    """Every message a tlog recorded, in and out."""
    log = mavutil.mavlink_connection(str(tlog))
    out = []
    while (msg := log.recv_match()) is not None:
        out.append(msg)
    return out


def sent_by_watch(tlog: Path) -> list[Any]:
    """The messages the watch's tlog recorded going out (source: this ground station)."""
    return [m for m in tlog_messages(tlog) if m.get_srcSystem() == GCS_SYSTEM_ID]


def located(viewer: Watched, n: int) -> bool:
    """Every vehicle placed in the mission frame in the latest snapshot."""
    if not viewer.snapshots:
        return False
    views = viewer.last().vehicles
    return len(views) == n and all(math.isfinite(v.x) and math.isfinite(v.y) for v in views)


@pytest.fixture
async def stub(tmp_path: Path) -> AsyncIterator[tuple[EmbeddedStub, Mission, int]]:
    """The bundled stub as a subprocess with three of line_formation's vehicles."""
    mission = line_formation(N)
    base = free_base_port(N)
    async with EmbeddedStub(
        mission,
        tmp_path / "stub",
        StubOptions(speed=SPEED, base_port=base, extra_args=["--no-gcs-link"]),
    ) as process:
        yield process, mission, base


# -- against the stub ---------------------------------------------------------------------


@pytest.mark.slow
async def test_watch_sees_the_stub_vehicles_on_the_ground_and_sends_nothing(
    stub: tuple[EmbeddedStub, Mission, int], tmp_path: Path
) -> None:
    """Silent watch on the ports the stub sends to: every vehicle heard, in the mission
    frame at its start, its mode and arming known; the stub received not one datagram."""
    process, mission, base = stub
    log_dir = tmp_path / "watch"
    links = watch_links(mission, base_port=base)
    async with watching(mission, links, silent=True, clock_speed=SPEED, log_dir=log_dir) as run:
        ids = mission.vehicle_ids()
        await until(
            lambda: located(run.viewer, N) and all(run.viewer.has("arming", i) for i in ids),
            what="every vehicle placed, its mode and arming reported",
        )
        outcome = await run.stop()
    snap = run.viewer.last()
    starts = mission.start_positions()
    for view, start in zip(snap.vehicles, starts, strict=True):
        assert (view.x, view.y) == pytest.approx(tuple(start), abs=0.3)
        assert view.alt == pytest.approx(0.0, abs=0.3)
        assert (view.mode, view.armed, view.link_ok) == ("AUTO.LOITER", False, True)
    assert snap.leader_vehicle_id is None and snap.nodes == ()  # nobody airborne
    for vid in ids:
        # (only the first: a stub held up 0.3 s wall by a busy machine is 1.5 s silent)
        assert run.viewer.of("link", vid)[0] == {"vehicle": vid, "state": "heard", "first": True}
        assert run.viewer.of("mode", vid) == [
            {"vehicle": vid, "mode": "AUTO.LOITER", "previous": None}
        ]
        assert run.viewer.of("arming", vid) == [{"vehicle": vid, "state": "disarmed"}]
    assert (outcome.reason, outcome.heard, outcome.not_heard) == ("stopped", ids, [])
    assert outcome.unlocated == [] and outcome.log_dir == log_dir
    recorded = {m.get_srcSystem() for m in tlog_messages(log_dir / TLOG)}
    assert recorded == set(mission.system_ids())  # all it heard, and nothing of its own
    assert len((log_dir / "trajectory.csv").read_text().splitlines()) > N
    kinds = [json.loads(line)["kind"] for line in (log_dir / EVENTS).read_text().splitlines()]
    assert kinds[0] == kinds[-1] == "phase" and kinds.count("link") >= N
    await process.stop()
    report = process.report()
    assert report is not None
    assert report["datagrams"]["in"] == 0  # the stub heard nothing from watch
    assert all(v["log"] == [{"t": 0.0, "event": "boot AUTO.LOITER"}] for v in report["vehicles"])


@pytest.mark.slow
async def test_watch_over_one_shared_port(tmp_path: Path) -> None:
    """The stub's vehicles all on one port (a radio, a router): the same --link for
    every vehicle is one link, each vehicle is told apart by system id and placed, and
    the watch's heartbeat goes once a second to each of their addresses and nowhere else."""
    mission = line_formation(N)
    port = free_base_port(1)
    url = f"udpin://127.0.0.1:{port}"
    links = watch_links(mission, [url] * N)
    options = StubOptions(speed=SPEED, shared_port=port)
    async with (
        EmbeddedStub(mission, tmp_path / "stub", options) as process,
        watching(mission, links, clock_speed=SPEED, log_dir=tmp_path / "watch") as run,
    ):
        # placed, and two heartbeat periods (vehicle time) since it could first answer
        await until(
            lambda: located(run.viewer, N) and run.viewer.last().t > 3.0,
            what="every vehicle placed",
        )
        outcome = await run.stop()
        await process.stop()
    assert outcome.heard == mission.vehicle_ids() and outcome.unlocated == []
    starts = mission.start_positions()
    for view, start in zip(run.viewer.last().vehicles, starts, strict=True):
        assert (view.x, view.y) == pytest.approx(tuple(start), abs=0.3)
    sent = sent_by_watch(tmp_path / "watch" / TLOG)
    assert sent and {m.get_type() for m in sent} == {"HEARTBEAT"}
    report = process.report()
    assert report is not None
    assert all(v["partner"] == ["127.0.0.1", port] for v in report["vehicles"])  # each heard it


def test_one_link_for_two_vehicles_of_one_system_id_is_refused(tmp_path: Path) -> None:
    """``--link`` may give several vehicles one link only if their system ids differ."""
    data = yaml.safe_load((ROOT / "missions" / "line_formation.yaml").read_text())
    data["vehicles"] = {
        "list": [
            {
                "id": k,
                "system_id": 7,
                "start": [10.0 * k, 0.0],
                "link": f"udpin://0.0.0.0:{1500 + k}",
            }
            for k in (1, 2)
        ]
    }
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(data))
    mission = load_mission(tmp_path / "m.yaml")
    url = "udpin://0.0.0.0:14550"
    with pytest.raises(LinkError, match=f"--link {url} is given to vehicles 1 and 2, which both"):
        watch_links(mission, [url, url])


class Flier:
    """MAVSDK on one stub vehicle's port, forwarding the link to watch's port (what a
    MAVLink router, or QGroundControl's forwarding, does in the field)."""

    def __init__(self, mav: Any, system: Any) -> None:
        self.mav = mav
        self.action = ActionAsync(system)
        self.telemetry = TelemetryAsync(system)

    @classmethod
    async def connect(cls, vehicle_port: int, watch_port: int) -> Flier:
        mav = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        await mav.add_any_connection(f"udpin://0.0.0.0:{vehicle_port}", ForwardingOption.ON)
        await mav.add_any_connection(f"udpout://127.0.0.1:{watch_port}", ForwardingOption.ON)
        system = await mav.first_autopilot(timeout_s=10.0)
        assert system is not None, "MAVSDK did not discover the stub vehicle"
        return cls(mav, system)

    async def take_off(self) -> None:
        health = self.telemetry.subscribe_health()
        try:
            async with asyncio.timeout(20):
                async for h in health:
                    if h.is_armable and h.is_home_position_ok:
                        break
        finally:
            await health.aclose()
        await self.action.arm()
        await self.action.takeoff()


@pytest.mark.slow
@pytest.mark.timeout(180)
async def test_watch_follows_a_swarm_that_mavsdk_flies(
    stub: tuple[EmbeddedStub, Mission, int],
) -> None:
    """MAVSDK arms the three stub vehicles, takes them off and lands them; watch, on
    MAVSDK's forwarded links, sees the arming, the modes, the formation's leader and
    nodes once they are airborne, and the landing."""
    _, mission, base = stub
    ports = free_base_port(N)
    fliers = [await Flier.connect(base + i, ports + i) for i in range(N)]
    links = [parse_link(f"udpin://127.0.0.1:{ports + i}") for i in range(N)]
    ids = mission.vehicle_ids()
    try:
        async with watching(mission, links, clock_speed=SPEED) as run:
            seen = run.viewer
            await until(lambda: located(seen, N), what="every vehicle placed")
            await asyncio.gather(*(f.take_off() for f in fliers))

            def airborne() -> bool:
                snap = seen.last()
                up = all(v.armed and v.alt > 1.5 for v in snap.vehicles)
                return up and snap.leader_vehicle_id is not None and len(snap.nodes) == N

            await until(airborne, what="the law's leader and nodes for the airborne swarm")
            snap = seen.last()
            for view, start in zip(snap.vehicles, mission.start_positions(), strict=True):
                assert (view.x, view.y) == pytest.approx(tuple(start), abs=1.0)  # straight up
                assert view.role in ("leader", "follower") and view.forces
            assert seen.has("leader_change", new=snap.leader_vehicle_id)
            await asyncio.gather(*(f.action.land() for f in fliers))
            await until(
                lambda: (
                    all(seen.has("arming", i, state="disarmed") for i in ids)
                    and not any(v.armed for v in seen.last().vehicles)
                ),
                timeout=40,
                what="every vehicle landed and disarmed",
            )
            outcome = await run.stop()
    finally:
        for f in fliers:
            f.mav.destroy()
    for vid in ids:
        assert [e["state"] for e in seen.of("arming", vid)] == ["disarmed", "armed", "disarmed"]
        modes = [e["mode"] for e in seen.of("mode", vid)]
        assert modes[0] == "AUTO.LOITER" and "AUTO.TAKEOFF" in modes
        assert modes[-2:] == ["AUTO.LAND", "AUTO.LOITER"]  # PX4 holds again once disarmed
    assert outcome.heard == ids and outcome.leader_changes


# -- what watch sends ---------------------------------------------------------------------


@pytest.mark.parametrize("silent", [False, True])
async def test_watch_sends_only_gcs_heartbeats_or_nothing(silent: bool, tmp_path: Path) -> None:
    """Eight vehicle seconds of watching two vehicles: they are sent a GCS HEARTBEAT a
    second each, or (silent) nothing at all; watch's own tlog agrees."""
    mission = line_formation(2)
    ports = [free_udp_port() for _ in range(2)]
    links = [parse_link(f"udpin://127.0.0.1:{p}") for p in ports]
    home = (mission.home.lat, mission.home.lon, mission.home.alt)
    async with fake_vehicles(ports, home) as vehicles:
        viewer = Watched()
        opts = WatchOptions(
            viewers=[viewer], silent=silent, duration=8.0, clock_speed=10.0, log_dir=tmp_path
        )
        outcome = await asyncio.wait_for(watch(mission, links, opts), 20)
        assert outcome.reason == "duration" and outcome.t_end >= 8.0
        assert outcome.heard == mission.vehicle_ids()
        sent = sent_by_watch(tmp_path / TLOG)
        got: list[Any] = []

        def all_arrived() -> bool:
            for v in vehicles:
                got.extend(v.received())
            return len(got) >= len(sent)

        await until(all_arrived, what="what the tlog says was sent, at the vehicles")
    if silent:
        assert sent == [] and got == []
    else:
        assert len(sent) >= 2 * 5  # ~ one a vehicle second, to each of the two
        assert {m.get_type() for m in sent} == {"HEARTBEAT"}
        assert {(m.get_type(), m.type) for m in got} <= {("HEARTBEAT", mavlink2.MAV_TYPE_GCS)}
    assert viewer.started and viewer.stopped


async def test_allow_commands_lets_the_operator_land_all_and_nothing_else() -> None:
    """``--allow-commands``: land all sends MAV_CMD_NAV_LAND to each armed vehicle in
    contact (and only COMMAND_LONG beside the heartbeat); with none armed it is refused."""
    mission = line_formation(2)
    ports = [free_udp_port() for _ in range(2)]
    links = [parse_link(f"udpin://127.0.0.1:{p}") for p in ports]
    home = (mission.home.lat, mission.home.lon, mission.home.alt)
    channel = OperatorChannel()
    async with (
        fake_vehicles(ports, home) as vehicles,
        watching(mission, links, clock_speed=SPEED, operator=channel) as run,
    ):
        await until(lambda: run.viewer.has("link", 1) and run.viewer.has("link", 2))
        with pytest.raises(ValueError, match="no armed vehicle"):
            await channel.command("land")
        vehicles[0].state.armed = True  # only vehicle 1 flies
        await until(lambda: run.viewer.has("arming", 1, state="armed"), what="vehicle 1 armed")
        assert await channel.command("land") == "land all: land sent to 1 vehicles"
        got: list[Any] = []

        def land_arrived() -> bool:
            got.extend(vehicles[0].received())
            return any(m.get_type() == "COMMAND_LONG" for m in got)

        await until(land_arrived, what="the LAND command at vehicle 1")
        commands = [m for m in got if m.get_type() == "COMMAND_LONG"]
        assert {(m.command, m.target_system) for m in commands} == {(mavlink2.MAV_CMD_NAV_LAND, 1)}
        assert {m.get_type() for m in got} <= {"HEARTBEAT", "COMMAND_LONG"}
        assert not any(m.get_type() == "COMMAND_LONG" for m in vehicles[1].received())
        (command,) = run.viewer.of("operator")
        assert command["action"] == "land" and command["vehicles"] == 1


# -- what the operator is told --------------------------------------------------------------


async def test_a_vehicle_that_goes_silent_is_lost_and_heard_again() -> None:
    """Vehicle 2's radio dies for longer than the link timeout, then comes back."""
    mission = line_formation(2)
    ports = [free_udp_port() for _ in range(2)]
    links = [parse_link(f"udpin://127.0.0.1:{p}") for p in ports]
    home = (mission.home.lat, mission.home.lon, mission.home.alt)
    async with (
        fake_vehicles(ports, home) as vehicles,
        watching(mission, links, silent=True, clock_speed=2.0) as run,  # timeout 0.75 s wall
    ):
        seen = run.viewer
        await until(lambda: seen.has("link", 1) and seen.has("link", 2), what="both heard")
        vehicles[1].paused = True  # its radio dies
        await until(lambda: seen.has("link", 2, state="lost"), what="vehicle 2 lost")
        (lost,) = seen.of("link", 2, state="lost")
        assert lost["silent_for"] > mission.flight.link_timeout
        await until(lambda: not seen.last().vehicles[1].link_ok)
        view = seen.last().vehicles[1]
        assert (view.role, view.drop_reason) == ("dropped", "link lost")
        vehicles[1].paused = False
        await until(lambda: seen.has("link", 2, state="heard", first=False), what="heard again")
        assert seen.of("link", 1) == [{"vehicle": 1, "state": "heard", "first": True}]
        await until(lambda: seen.last().message == "vehicle 2 heard again", what="the status line")


async def test_a_vehicle_without_an_origin_stays_unplaced_and_the_snapshot_says_so() -> None:
    mission = line_formation(1)
    port = free_udp_port()
    async with (
        fake_vehicles([port], None),
        watching(mission, [parse_link(f"udpin://127.0.0.1:{port}")], clock_speed=SPEED) as run,
    ):
        await until(lambda: run.viewer.has("mode", 1) and bool(run.viewer.snapshots))
        await until(lambda: run.viewer.last().vehicles[0].drop_reason != "not heard")
        view = run.viewer.last().vehicles[0]
        assert math.isnan(view.x) and math.isnan(view.y)
        assert (view.role, view.drop_reason, view.link_ok) == ("dropped", "origin unknown", True)
        outcome = await run.stop()
    assert outcome.heard == [1] and outcome.unlocated == [1]


def test_notices_report_modes_arming_failsafe_battery_texts_and_strangers() -> None:
    """The fleet's changes as operator events, from real encoded messages."""
    mav = vehicle_mav(1)
    fleet = FleetState(np.array([1]), (47.397742, 8.545594, 488.0))
    notices = FleetNotices(1)
    v = VehicleState()

    def feed(*msgs: Any, now: float = 0.0) -> list[tuple[str, dict[str, Any]]]:
        for msg in msgs:
            fleet.apply(0, over_the_wire(mav, msg), now)
        return [(n.kind, n.fields) for n in notices.update(fleet, now, 1.5)]

    assert feed(heartbeat(v)) == [
        ("link", {"state": "heard", "first": True}),
        ("mode", {"mode": "AUTO.LOITER", "previous": None}),
        ("arming", {"state": "disarmed"}),
    ]
    assert feed(heartbeat(v)) == []
    v.armed, v.mode = True, "AUTO.TAKEOFF"
    assert feed(heartbeat(v)) == [
        ("mode", {"mode": "AUTO.TAKEOFF", "previous": "AUTO.LOITER"}),
        ("arming", {"state": "armed"}),
    ]
    v.status = mavlink2.MAV_STATE_CRITICAL
    text = mavlink2.MAVLink_statustext_message(mavlink2.MAV_SEVERITY_WARNING, b"Failsafe: RTL")
    assert feed(heartbeat(v), text) == [
        ("failsafe", {"state": "on", "status": "CRITICAL"}),
        ("text", {"severity": "WARNING", "text": "Failsafe: RTL"}),
    ]
    battery = mavlink2.MAVLink_battery_status_message(
        0, 0, 0, 0, [0] * 10, 0, 0, 0, battery_remaining=4,
        charge_state=mavlink2.MAV_BATTERY_CHARGE_STATE_CRITICAL,
    )  # fmt: skip
    (kind, fields), *_ = feed(battery)
    assert (kind, fields["state"], fields["remaining"]) == ("battery", "critical", 0.04)
    stranger = vehicle_mav(7)
    fleet.apply(0, over_the_wire(stranger, heartbeat(v)), 0.0)
    assert feed() == [("foreign", {"system_id": 7, "expected": 1})]
    assert feed(now=2.0) == [("link", {"state": "lost", "silent_for": 2.0})]


async def test_a_signal_ends_the_watch_and_its_handler_is_removed() -> None:
    mission = line_formation(1)
    port = free_udp_port()
    async with (
        fake_vehicles([port], None),
        watching(mission, [parse_link(f"udpin://127.0.0.1:{port}")], signals=True) as run,
    ):
        await until(lambda: run.viewer.has("phase", phase="watch"))  # handlers installed
        os.kill(os.getpid(), signal.SIGINT)
        outcome = await asyncio.wait_for(run.task, 10)
    assert outcome.reason == "stopped" and run.viewer.stopped
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


# -- errors ---------------------------------------------------------------------------------


async def test_a_link_that_cannot_be_opened_is_one_clear_error() -> None:
    mission = line_formation(2)
    taken = await open_peer(free_udp_port())
    assert taken.transport is not None
    port = taken.transport.get_extra_info("sockname")[1]
    links = [
        parse_link(f"udpin://127.0.0.1:{free_udp_port()}"),
        parse_link(f"udpin://127.0.0.1:{port}"),
    ]
    viewer = Watched()
    try:
        with pytest.raises(OSError, match=rf"^link udpin://127.0.0.1:{port} \(vehicle 2\): "):
            await watch(mission, links, WatchOptions(viewers=[viewer]))
    finally:
        taken.transport.close()
    assert viewer.started and viewer.stopped


def test_watch_links_one_per_vehicle_else_the_missions_else_px4_sitls() -> None:
    mission = line_formation(2)
    assert [str(x) for x in watch_links(mission, base_port=15000)] == [
        "udpin://0.0.0.0:15000",
        "udpin://0.0.0.0:15001",
    ]
    urls = ["udpin://0.0.0.0:14550", "udpout://10.0.0.7:14540"]
    assert [str(x) for x in watch_links(mission, urls)] == urls
    with pytest.raises(LinkError, match="1 links given, the mission has 2 vehicles"):
        watch_links(mission, urls[:1])
    with pytest.raises(LinkError, match="unknown scheme"):
        watch_links(mission, ["udp://x:1", urls[1]])
