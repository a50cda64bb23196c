"""The default mission flown on real PX4 SITL (PX4's own SIH quadrotor), judged by PX4.

PX4's ports are fixed, so each test flies one real flight (about a minute and a half in
real time, half a minute for the short leg at twice real time) and they never overlap.
Positions, arming and landing are read from what PX4 itself sent (the flight's tlog),
not from the controller's view of them.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import os
import signal
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil

from swarm_ctl.flight.fly import FlyOptions, FlyOutcome, fly
from swarm_ctl.flight.outcome import Exit
from swarm_ctl.flight.px4_sitl import BUNDLE_ENV, TARBALL
from swarm_ctl.mavlink.geo import MapProjection
from swarm_ctl.mission import Mission, load_mission
from swarm_ctl.view.snapshot import SwarmSnapshot
from tests.fly.conftest import (
    ROOT,
    assert_ticks_in_vehicle_time,
    logged,
    own_rate,
    phase_wall,
    setpoints_per_vehicle_second,
    variant,
)

DEFAULT = ROOT / "missions" / "line_formation.yaml"
D = 10.0  # the default mission's spacing
#: PX4's velocity loop as the mission's law needs it: with PX4's default velocity gain
#: (MPC_XY_VEL_P_ACC = 1.8) the multicopter follows a velocity setpoint ~0.7 s late
#: (measured on SIH; the stub's lag is 0.25 s), the followers circle the leader in a
#: limit cycle at the target, never form and pass within 0.3 m of each other. At 4.0
#: the lag is ~0.3 s and the default mission forms as it does on the stub.
PX4_TUNING = {"MPC_XY_VEL_P_ACC": 4.0}
BUNDLE = Path(os.environ.get(BUNDLE_ENV) or ROOT.parent / "shared" / "px4-sitl")

pytestmark = pytest.mark.skipif(
    not (BUNDLE / TARBALL).is_file(),
    reason=f"no PX4 SITL bundle at {BUNDLE}: set {BUNDLE_ENV} to a folder with {TARBALL} "
    "(px4-sitl's build.sh builds it from PX4-Autopilot)",
)


@dataclass
class Px4Track:
    """What one vehicle's PX4 sent, from the tlog."""

    positions: list[tuple[float, float, float]] = field(default_factory=list)  # t, east, north
    last_heartbeat: Any = None
    last_landed_state: int | None = None


def read_tlog(path: Path, mission: Mission) -> dict[int, Px4Track]:
    """Each system's GLOBAL_POSITION_INT in the mission frame (PX4's own projection around
    the mission's home) and its last HEARTBEAT and landed state, by system id."""
    proj = MapProjection(mission.home.lat, mission.home.lon)
    tracks = {sid: Px4Track() for sid in mission.system_ids()}
    mlog = mavutil.mavlink_connection(str(path))
    while (msg := mlog.recv_match()) is not None:
        track = tracks.get(msg.get_srcSystem())
        if track is None or msg.get_srcComponent() != 1:
            continue  # our own messages, or not the autopilot
        kind = msg.get_type()
        if kind == "GLOBAL_POSITION_INT":
            north, east = proj.project(msg.lat * 1e-7, msg.lon * 1e-7)
            track.positions.append((msg._timestamp, east, north))
        elif kind == "HEARTBEAT":
            track.last_heartbeat = msg
        elif kind == "EXTENDED_SYS_STATE":
            track.last_landed_state = msg.landed_state
    return tracks


def min_separation(tracks: Mapping[int, Px4Track], bin_s: float = 0.1) -> float:
    """The smallest horizontal distance between two vehicles, positions taken in
    ``bin_s`` bins of tlog time (PX4 sends GLOBAL_POSITION_INT at ~50 Hz)."""
    bins: dict[int, dict[int, tuple[float, float]]] = {}
    for sid, track in tracks.items():
        for t, x, y in track.positions:
            bins.setdefault(int(t / bin_s), {})[sid] = (x, y)
    best = math.inf
    for at in bins.values():
        for (xa, ya), (xb, yb) in itertools.combinations(at.values(), 2):
            best = min(best, math.hypot(xa - xb, ya - yb))
    return best


def assert_down_by_px4(tracks: Mapping[int, Px4Track], except_ids: tuple[int, ...] = ()) -> None:
    """PX4's last word on each vehicle: disarmed (HEARTBEAT) and on the ground."""
    armed = mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    for sid, track in tracks.items():
        if sid in except_ids:
            continue
        assert track.last_heartbeat is not None, sid
        assert not track.last_heartbeat.base_mode & armed, (sid, track.last_heartbeat)
        assert track.last_landed_state == mavutil.mavlink.MAV_LANDED_STATE_ON_GROUND, sid


class KillInFormation:
    """A viewer that SIGKILLs one PX4 instance ``after`` s into the formation phase."""

    def __init__(self, pid_file: Path, after: float) -> None:
        self.pid_file, self.after = pid_file, after
        self.formation_start: float | None = None
        self.killed_at: float | None = None

    async def start(self) -> None:
        return None

    def snapshot(self, snapshot: SwarmSnapshot) -> None:
        if snapshot.phase != "formation" or self.killed_at is not None:
            return
        if self.formation_start is None:
            self.formation_start = snapshot.t
        if snapshot.t - self.formation_start >= self.after:
            os.kill(int(self.pid_file.read_text()), signal.SIGKILL)
            self.killed_at = snapshot.t

    def event(self, kind: str, t: float, fields: Mapping[str, Any]) -> None:
        return None

    async def stop(self) -> None:
        return None


def fly_px4(
    log_dir: Path,
    viewers: tuple[Any, ...] = (),
    speed: float | None = None,
    mission: Mapping[str, Any] | None = None,
) -> FlyOutcome:
    """The default mission with :data:`PX4_TUNING` (and ``mission``'s sections merged),
    on PX4 SITL, in real time unless ``speed`` (PX4_SIM_SPEED_FACTOR)."""
    log_dir.mkdir(parents=True)
    sections = {**(mission or {})}
    sections["flight"] = {**sections.get("flight", {}), "px4_params": PX4_TUNING}
    path = variant(DEFAULT, log_dir.parent / "mission.yaml", **sections)
    opts = FlyOptions(
        log_dir=log_dir, sitl_speed=speed, sitl="px4", px4_bundle=BUNDLE, live=False,
        viewers=viewers,
    )  # fmt: skip
    return asyncio.run(fly(load_mission(path), path, opts))


def assert_timed_as_px4_runs(log: Path, system_ids: list[int]) -> dict[str, Any]:
    """The controller's bring-up measurement of each PX4's clock against PX4's own
    stamps over the same stretch of wall time (least squares on every one), and the
    clock run at the fleet's rate; returns the event's fields."""
    (event,) = [e for e in logged(log, "clock_rate") if e.fields["reason"] == "bring-up"]
    w0 = event.wall - event.fields["window"]
    for sid in system_ids:
        truth = own_rate(log / "flight.tlog", sid, w0, event.wall)
        assert event.fields["rates"][str(sid)] == pytest.approx(truth, rel=5e-3), sid
    assert event.fields["speed"] == pytest.approx(event.fields["measured"], rel=3e-3)
    return event.fields


def assert_no_px4_left(log_dir: Path) -> None:
    """Every instance the flight started is gone (its pid no longer exists)."""
    pid_files = sorted((log_dir / "px4").glob("instance_*/px4.pid"))
    assert pid_files
    for f in pid_files:
        with pytest.raises(ProcessLookupError):
            os.kill(int(f.read_text()), 0)


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> tuple[FlyOutcome, Path]:
    log = tmp_path_factory.mktemp("px4") / "log"
    return fly_px4(log), log


def test_px4_forms_lands_and_disarms(flown: tuple[FlyOutcome, Path]) -> None:
    outcome, log = flown
    r = outcome.result
    assert r.ok, r.reason
    assert str(r.phase) == "done" and r.arrived and not r.drops
    assert r.formation_reached_at is not None
    assert outcome.verdict.code is Exit.OK, outcome.verdict.reasons()
    assert_no_px4_left(log)
    mission = load_mission(DEFAULT)
    tracks = read_tlog(log / "flight.tlog", mission)
    assert all(len(t.positions) > 100 for t in tracks.values())
    assert min_separation(tracks) > mission.safety_radius
    assert_down_by_px4(tracks)


def test_px4_clock_is_measured_as_px4_keeps_it(flown: tuple[FlyOutcome, Path]) -> None:
    """PX4 SITL "in real time" runs its clock a little slow (SIH's lockstep loop sleeps
    its period after computing it): the controller measures and flies that rate."""
    _, log = flown
    fields = assert_timed_as_px4_runs(log, load_mission(DEFAULT).system_ids())
    assert fields["speed"] == pytest.approx(1.0, rel=0.05)


def test_px4_logs_are_kept(flown: tuple[FlyOutcome, Path]) -> None:
    """The tlog reads with pymavlink, in time order, and every instance left its ULog."""
    _, log = flown
    mlog = mavutil.mavlink_connection(str(log / "flight.tlog"))
    last, count = 0.0, 0
    while (msg := mlog.recv_match()) is not None:
        assert msg._timestamp >= last - 1e-3
        last, count = msg._timestamp, count + 1
    assert count > 10_000
    for i in range(load_mission(DEFAULT).vehicles.n):
        ulogs = list((log / "px4" / f"instance_{i}" / "log").glob("**/*.ulg"))
        assert ulogs and max(u.stat().st_size for u in ulogs) > 100_000, i


#: the killed-vehicle flight: four PX4 on a shorter leg at twice real time (PX4's own
#: lockstep speed factor), so the kill, the re-formation and the landing take half a
#: minute of wall time rather than a minute and a half
KILL_LEG = {"vehicles": {"count": 4}, "target": {"position": [140.0, 80.0]}}


def test_px4_vehicle_killed_in_formation(tmp_path: Path) -> None:
    """Vehicle 4's PX4 killed 3 s into the formation phase: it is dropped as silent,
    the three others form (after the kill), reach the target and land."""
    killer = KillInFormation(tmp_path / "log" / "px4" / "instance_3" / "px4.pid", after=3.0)
    outcome = fly_px4(tmp_path / "log", viewers=(killer,), speed=2.0, mission=KILL_LEG)
    r = outcome.result
    assert killer.killed_at is not None
    assert r.ok, r.reason
    assert {d.vehicle_id: d.reason for d in r.drops} == {4: "silent"}
    assert r.formation_reached_at is not None and r.formation_reached_at > killer.killed_at
    assert r.arrived and r.final_formation_error < 0.2 * D
    # the flight went on without it, and the verdict names the dead instance first
    assert outcome.verdict.code is Exit.SIM_DIED
    assert outcome.verdict.findings[0].text.startswith(
        "PX4 instance 3 (vehicle 4) died mid-flight (exit -9)"
    )
    assert {f.code for f in outcome.verdict.findings} == {Exit.SIM_DIED, Exit.LOST}
    assert_no_px4_left(tmp_path / "log")
    mission = load_mission(tmp_path / "mission.yaml")
    tracks = read_tlog(tmp_path / "log" / "flight.tlog", mission)
    assert_down_by_px4(tracks, except_ids=(4,))
    others = {sid: t for sid, t in tracks.items() if sid != 4}
    assert min_separation(others) > mission.safety_radius


def test_px4_at_twice_real_time_is_flown_in_its_own_time(tmp_path: Path) -> None:
    """``--sitl px4 --sitl-speed 2``: two PX4 with PX4_SIM_SPEED_FACTOR=2 on a short leg.
    The controller flies at the rate PX4's clocks show (SIH reaches a little under 2),
    20 ticks a second of PX4's time, and PX4 lands both."""
    short = {
        "vehicles": {"count": 2},
        "target": {"position": [80.0, 40.0]},
        "flight": {"hold_time": 3.0},
    }
    outcome = fly_px4(tmp_path / "log", speed=2.0, mission=short)
    log = tmp_path / "log"
    r = outcome.result
    assert r.ok, r.reason
    assert_no_px4_left(log)
    fields = assert_timed_as_px4_runs(log, [1, 2])
    assert fields["speed"] == pytest.approx(2.0, rel=0.1)
    w0, w1 = phase_wall(log, "formation"), phase_wall(log, "hold")
    for sid in (1, 2):
        rate = setpoints_per_vehicle_second(log / "flight.tlog", sid, w0, w1)
        assert_ticks_in_vehicle_time(rate, 20.0)
    mission = load_mission(log / "mission.yaml")
    tracks = read_tlog(log / "flight.tlog", mission)
    assert min_separation(tracks) > mission.safety_radius
    assert_down_by_px4(tracks)
