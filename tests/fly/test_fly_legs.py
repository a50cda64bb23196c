"""Missions of several legs and with a moving target flown through the stub: each keeps
its promise (every leg reached and held formed, the formation at the last leg's target
at the end, no collision in the stub's ground truth, exit 0) and the flight log and
metrics tell the legs apart."""

from __future__ import annotations

import asyncio
import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from swarm_ctl.flight.outcome import Exit
from swarm_ctl.mission import Mission, load_mission
from swarm_ctl.record.trajectory import Trajectory, read_trajectory
from tests.fly.conftest import ROOT, fly_file, lean

SPEED = 6.0  # as test_fly_missions: one flight ~15-25 s of wall time on this machine


@dataclass(frozen=True)
class Flown:
    mission: Mission
    outcome: Any
    traj: Trajectory
    events: list[dict[str, Any]]

    def of(self, kind: str) -> list[dict[str, Any]]:
        return [e for e in self.events if e["kind"] == kind]


@cache
def _flown(name: str, tmp: Path) -> Flown:
    tmp.mkdir(parents=True, exist_ok=True)
    path = lean(ROOT / "missions" / name, tmp / name)
    outcome = asyncio.run(fly_file(path, tmp / "log", speed=SPEED))
    log = outcome.log_dir
    events = [json.loads(line) for line in (log / "events.jsonl").read_text().splitlines()]
    return Flown(load_mission(path), outcome, read_trajectory(log / "trajectory.csv"), events)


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
    # while the target drives on (and turns the corner), the row holds together and
    # the leader stays with the target
    assert leg["max_formation_error_held"] < 0.25 * d, leg
    assert leg["max_leader_distance_held"] < run.mission.route[0].reach_radius, leg
