"""Missions of several legs and with a moving target flown through the stub: each keeps
its promise (every leg reached and held formed, the formation at the last leg's target
at the end, no collision in the stub's ground truth, exit 0) and the flight log and
metrics tell the legs apart."""

from __future__ import annotations

import asyncio
import json
import socket
import time
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.flight.outcome import Exit
from swarm_ctl.flight.sequence import SNAPSHOT_RATE
from swarm_ctl.mavlink.geo import MapProjection
from swarm_ctl.mission import Mission, load_mission
from swarm_ctl.record.trajectory import Trajectory, read_trajectory
from swarm_ctl.view.observe import FormationObserver
from swarm_ctl.view.replay import LogFold
from swarm_ctl.view.replay_log import read_log
from swarm_ctl.view.snapshot import SwarmSnapshot
from tests.fly.conftest import ROOT, Recorder, fly_file, lean
from tests.ports import free_base_port

SPEED = 6.0  # as test_fly_missions: one flight ~15-25 s of wall time on this machine


@dataclass(frozen=True)
class Flown:
    mission: Mission
    outcome: Any
    traj: Trajectory
    events: list[dict[str, Any]]
    seen: Recorder  # what the flight's viewers were given

    def of(self, kind: str) -> list[dict[str, Any]]:
        return [e for e in self.events if e["kind"] == kind]


@cache
def _flown(name: str, tmp: Path) -> Flown:
    tmp.mkdir(parents=True, exist_ok=True)
    path = lean(ROOT / "missions" / name, tmp / name)
    seen = Recorder()
    outcome = asyncio.run(fly_file(path, tmp / "log", speed=SPEED, viewers=[seen]))
    log = outcome.log_dir
    events = [json.loads(line) for line in (log / "events.jsonl").read_text().splitlines()]
    traj = read_trajectory(log / "trajectory.csv")
    return Flown(load_mission(path), outcome, traj, events, seen)


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> Any:
    root = tmp_path_factory.mktemp("legs")
    return lambda name: _flown(name, root / name.removesuffix(".yaml"))


def _assert_kept_its_promise(run: Flown) -> None:
    r, m = run.outcome.result, run.outcome.metrics
    assert run.outcome.verdict.code is Exit.OK, run.outcome.verdict.line("x", r.reason)
    assert r.ok and str(r.phase) == "done" and r.arrived and r.formed and not r.drops
    assert m["collisions"]["total"] == 0
    assert m["min_pairwise_distance"] > run.mission.safety_radius
    assert run.outcome.stub_report["collisions"] == []  # the stub's ground truth agrees
    assert all(not v["armed"] for v in run.outcome.stub_report["vehicles"])
    n_legs = len(run.mission.route)
    assert [leg["leg"] for leg in m["legs"]] == list(range(n_legs))
    assert all(leg["formed_at_hold"] for leg in m["legs"]), m["legs"]
    holds = [e for e in run.of("phase") if e["phase"] == "hold"]
    assert [h["leg"] for h in holds] == list(range(n_legs))
    assert all(h["formed"] for h in holds)
    assert [e["leg"] for e in run.of("leg")] == list(range(n_legs))
    # ends formed at the last leg: the final row within 0.05·d of its nodes there
    assert m["final_formation_error"] < 0.05 * run.mission.leg_formation(n_legs - 1).spacing


def test_legs_survey_flies_every_leg_and_lands_formed_at_the_last(flown: Any) -> None:
    run: Flown = flown("legs_survey.yaml")
    _assert_kept_its_promise(run)
    m = run.outcome.metrics
    starts = [leg["t_start"] for leg in m["legs"]]
    assert starts == sorted(starts)
    for leg in m["legs"]:  # every leg arrives along its approach line
        assert abs(leg["alpha_at_reach_deg"]) < 2.0, leg
    # the leader is chosen again for each leg: the first leg's leader is not the one
    # closest to B, and the log says why it changed
    reasons = {e["reason"] for e in run.of("leader_change")}
    assert "leg" in reasons
    # the final formation is the last leg's: a centred line at its target
    last = run.mission.route[-1]
    lead = int(run.traj.leader[-1])
    end = run.traj.pos[-1, lead]
    assert last.position is not None
    assert np.hypot(*(end - np.asarray(last.position))) < last.reach_radius


def test_moving_target_is_tracked_in_formation(flown: Any) -> None:
    run: Flown = flown("moving_target.yaml")
    _assert_kept_its_promise(run)
    (leg,) = run.outcome.metrics["legs"]
    d = run.mission.formation.spacing
    # while the target drives on and turns its corner, the row holds together (0.6 m in
    # simulate) and the leader stays with the target (0.8 m in simulate)
    assert leg["max_formation_error_held"] < 0.15 * d, leg
    assert leg["max_leader_distance_held"] < 0.25 * run.mission.route[0].reach_radius, leg


def _steered(run: Flown) -> list[SwarmSnapshot]:
    return [s for s in run.seen.snapshots if s.phase in ("formation", "hold")]


def _replayed(run: Flown, snaps: list[SwarmSnapshot]) -> list[SwarmSnapshot]:
    """The replay's snapshot of the flight's log at each of ``snaps``' times."""
    fold = LogFold(read_log(run.outcome.log_dir), FormationObserver)
    out = []
    for snap in snaps:
        fold.move(snap.t)
        out.append(fold.snapshot())
    return out


def test_viewers_and_replay_see_the_moving_target_where_it_is(flown: Any) -> None:
    """The flight's snapshots carry the target where its track has it now (not where
    the mission starts it), with its velocity; the replay of the log shows the same."""
    run: Flown = flown("moving_target.yaml")
    motion = run.mission.route[0].motion
    assert motion is not None
    start = next(e["t"] for e in run.of("phase") if e["phase"] == "formation")
    before = [s for s in run.seen.snapshots if s.phase in ("arm", "climb")]
    assert before, "the viewers saw the climb"
    for snap in before:  # the track starts with the formation: it waits at its start
        assert (snap.target, snap.target_velocity) == (run.mission.route[0].start, (0.0, 0.0))
    snaps = _steered(run)
    assert len(snaps) > 20
    for snap in snaps:
        # the flight's leg began at its tick, its phase event a few ms later (at 3 m/s
        # 0.1 m; by a corner waypoint, the segment before or after it)
        want = motion.state(snap.t - start)
        assert snap.target == pytest.approx(tuple(want.position), abs=0.1), snap.t
        velocities = [tuple(motion.state(snap.t - start + dt).velocity) for dt in (-0.03, 0, 0.03)]
        assert any(snap.target_velocity == pytest.approx(v, abs=1e-6) for v in velocities)
        assert (snap.leg, snap.legs) == (0, 1)
    # it drove east and turned north: the viewers saw it move far from where it began
    first, last = snaps[0].target, snaps[-1].target
    # the first steered snapshot comes within a snapshot period or two (the viewers get
    # SNAPSHOT_RATE a wall second: SPEED / SNAPSHOT_RATE vehicle seconds apart), so
    # the target is still that close to where the track starts (3 m/s)
    period = SPEED / SNAPSHOT_RATE
    assert snaps[0].t - start <= 2 * period
    assert first == pytest.approx(run.mission.route[0].start, abs=3.0 * 2 * period)
    assert last[0] == pytest.approx(220.0) and last[1] > 75.0, last
    every = snaps[:: max(1, len(snaps) // 15)]
    for flew, replayed in zip(every, _replayed(run, every), strict=True):
        assert replayed.target == pytest.approx(flew.target, abs=0.1), flew.t
        assert replayed.target_velocity == pytest.approx(flew.target_velocity, abs=1e-6)
        assert (replayed.leg, replayed.legs) == (0, 1)


def test_viewers_and_replay_see_each_leg_in_turn(flown: Any) -> None:
    run: Flown = flown("legs_survey.yaml")
    snaps = _steered(run)
    legs = [s.leg for s in snaps]
    assert legs == sorted(legs) and set(legs) == {0, 1, 2}  # in turn, each one
    for snap in snaps:
        assert snap.legs == 3
        assert snap.target == run.mission.route[snap.leg].position
    firsts = [snaps[legs.index(k)] for k in range(3)]
    lasts = [snaps[len(legs) - 1 - legs[::-1].index(k)] for k in range(3)]
    for flew, replayed in zip(firsts + lasts, _replayed(run, firsts + lasts), strict=True):
        assert (replayed.leg, replayed.legs) == (flew.leg, 3), flew.t
        assert replayed.target == flew.target


class Boat:
    """A MAVLink system (id 42) that is no vehicle of the mission: it drives east at
    ``speed`` m/s of the vehicles' time from ``start`` and reports GLOBAL_POSITION_INT at
    10 Hz over real UDP to the controller's follow link; once the flight holds, it falls
    silent for ``silence`` wall seconds (its link lost), then reports again."""

    def __init__(self, port: int, home: tuple[float, float], start: tuple[float, float],
                 speed: float, events: Recorder, silence: float) -> None:  # fmt: skip
        self.port, self.start, self.speed = port, start, speed
        self.projection = MapProjection(*home)
        self.events, self.silence = events, silence
        self.mav = mavlink2.MAVLink(None, srcSystem=42, srcComponent=1)
        self.sent = 0

    def _held(self) -> bool:
        return any(k == "phase" and f["phase"] == "hold" for k, _, f in self.events.events)

    async def run(self) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        t0, silent_until = time.monotonic(), None
        try:
            while True:
                now = time.monotonic()
                if silent_until is None and self._held():
                    silent_until = now + self.silence
                if silent_until is None or now >= silent_until:
                    east = self.start[0] + self.speed * SPEED * (now - t0)
                    lat, lon = self.projection.reproject(self.start[1], east)
                    msg = mavlink2.MAVLink_global_position_int_message(
                        int((now - t0) * 1000), int(lat * 1e7), int(lon * 1e7), 0, 0,
                        0, int(self.speed * 100), 0, 0,
                    )  # fmt: skip
                    sock.sendto(msg.pack(self.mav), ("127.0.0.1", self.port))
                    self.sent += 1
                await asyncio.sleep(0.1)  # its own report rate, wall clock
        finally:
            sock.close()


def test_a_followed_target_is_tracked_and_its_loss_holds_the_swarm(tmp_path: Path) -> None:
    """``follow:`` a boat on its own link: the swarm forms on it and tracks it; when the
    boat falls silent the log says target_lost and every vehicle holds its position
    (the boat drives on unseen), then target_found and the formation goes on, and the
    mission ends formed, without collision, exit 0."""
    port = free_base_port(1)
    src = ROOT / "missions" / "moving_target.yaml"
    data = yaml.safe_load(src.read_text())
    data["target"] = {
        "follow": {"link": f"udpin://127.0.0.1:{port}", "system_id": 42},
        "approach_angle": "0deg",
        "reach_radius": 10.0,
    }
    data["flight"]["hold_time"] = 30.0
    path = tmp_path / "follow.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    path = lean(path, tmp_path / "follow_lean.yaml")
    mission = load_mission(path)
    recorder = Recorder()
    boat = Boat(port, (mission.home.lat, mission.home.lon), (100.0, 60.0), 2.0, recorder, 1.5)

    async def both() -> Any:
        task = asyncio.create_task(boat.run())
        try:
            return await fly_file(path, tmp_path / "log", speed=SPEED, viewers=[recorder])
        finally:
            task.cancel()

    outcome = asyncio.run(both())
    log = outcome.log_dir
    events = [json.loads(line) for line in (log / "events.jsonl").read_text().splitlines()]
    run = Flown(mission, outcome, read_trajectory(log / "trajectory.csv"), events, recorder)
    _assert_kept_its_promise(run)
    lost, found = run.of("target_lost"), run.of("target_found")
    assert len(lost) == 1 and len(found) == 2, (lost, found)  # found: before arming, again
    t_lost, t_found = lost[0]["t"], found[1]["t"]
    assert t_found - t_lost > 2 * mission.flight.link_timeout
    window = (run.traj.t >= t_lost + 1.0) & (run.traj.t <= t_found)
    assert window.sum() >= 5
    moved = np.hypot(*(run.traj.pos[window] - run.traj.pos[window][0]).transpose(2, 0, 1))
    assert moved.max() < 2.0, moved.max()  # held while the boat drove on unseen
    # and it followed the boat: at the end the leader is with it, far east of the start
    assert run.traj.pos[-1, int(run.traj.leader[-1])][0] > 200.0
    # the viewers saw the boat where it was reported, moving east (not the home the
    # mission file gives a followed target), and the replay of the log agrees with them
    snaps = [s for s in _steered(run) if s.t < t_lost or s.t > t_found + 1.0]
    assert all(s.target[1] == pytest.approx(60.0, abs=0.1) for s in snaps)
    assert snaps[-1].target[0] - snaps[0].target[0] > 50.0
    assert all(s.target_velocity[0] == pytest.approx(2.0, abs=0.2) for s in snaps)
    every = snaps[:: max(1, len(snaps) // 10)]
    for flew, replayed in zip(every, _replayed(run, every), strict=True):
        # replay interpolates the log's reports (one per trajectory sample)
        assert replayed.target == pytest.approx(flew.target, abs=0.5), flew.t
