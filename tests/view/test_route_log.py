"""Replay's leg and target at any log time, from the mission's route and the log's
``phase`` and ``target`` events (a followed target's reports interpolated)."""

from __future__ import annotations

import math

import pytest
import yaml

from swarm_ctl.mission import Mission, load_mission
from swarm_ctl.view.replay_log import LogEvent
from swarm_ctl.view.route_log import RouteLog
from tests.view import fakes


def _ev(t: float, kind: str, **fields: object) -> LogEvent:
    return LogEvent(t, kind, dict(fields), math.nan)


def test_each_leg_from_its_formation_phase_and_a_velocity_target_moving_from_there() -> None:
    raw = yaml.safe_load((fakes.ROOT / "missions/legs_survey.yaml").read_text())
    raw["legs"][1]["velocity"] = [0.0, 2.0]  # B drives north at 2 m/s from its leg's start
    route = RouteLog(Mission.model_validate(raw), [
        _ev(1.0, "phase", phase="climb"),
        _ev(10.0, "phase", phase="formation", leg=0),
        _ev(30.0, "phase", phase="hold", leg=0),
        _ev(33.0, "phase", phase="formation", leg=1),
        _ev(50.0, "phase", phase="formation", leg=2),
    ])  # fmt: skip
    assert [route.leg_at(t) for t in (0.0, 10.0, 32.9, 33.0, 49.0, 99.0)] == [0, 0, 0, 1, 1, 2]
    assert route.count == 3
    assert route.law_target(20.0) is None  # fixed: the law's own params.target
    b = route.target_at(38.0)
    assert b is not None
    assert b.position.tolist() == pytest.approx([160.0, 170.0])  # 5 s at 2 m/s north of B
    assert b.velocity.tolist() == [0.0, 2.0]
    assert route.law_target(38.0) is not None


def test_a_followed_target_between_its_reports() -> None:
    raw = yaml.safe_load((fakes.ROOT / "missions/line_formation.yaml").read_text())
    raw["target"] = {"follow": {"link": "udpin://127.0.0.1:15600", "system_id": 42},
                     "approach_angle": "0deg", "reach_radius": 10.0}  # fmt: skip
    mission = Mission.model_validate(raw)
    none = RouteLog(mission, [_ev(5.0, "phase", phase="formation", leg=0)])
    assert none.target_at(6.0) is None  # never reported: unknown, not home
    route = RouteLog(mission, [
        _ev(5.0, "phase", phase="formation", leg=0),
        _ev(5.1, "target", x=50.0, y=10.0, leg=0),
        _ev(6.1, "target", x=53.0, y=10.0, leg=0),
    ])  # fmt: skip
    mid = route.target_at(5.6)
    assert mid is not None
    assert mid.position.tolist() == pytest.approx([51.5, 10.0])
    assert mid.velocity.tolist() == pytest.approx([3.0, 0.0])
    after = route.target_at(9.0)  # after the last report: where it was last seen
    assert after is not None and after.position.tolist() == [53.0, 10.0]


def test_a_log_older_than_legs_is_its_one_leg() -> None:
    mission = load_mission(fakes.ROOT / "missions/moving_target.yaml")
    route = RouteLog(mission, [_ev(4.0, "phase", phase="formation")])  # no leg field
    state = route.target_at(14.0)
    assert route.leg_at(14.0) == 0 and state is not None
    assert state.position.tolist() == pytest.approx([130.0, 60.0])  # 10 s east at 3 m/s
