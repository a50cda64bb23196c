"""The paper's Fig. 5 with a target that moves, and with a second leg: the formation is
still reached at δ_d to the heading, α is back to 0 at the reach radius, no collision,
and the swarm stays with the target (docs/control-law.md, "A moving target").

The fig5 missions are the paper's (d = 60 m, Table I gains, max_speed 15 m/s); their
target drives north (across the approach direction β_d = 0) at 3 m/s, or circles at
5 m/s, from the start of the run.
"""

from __future__ import annotations

import math
from functools import cache
from typing import Any

import numpy as np
import pytest
import yaml

from swarm_ctl.control import FormationReached, LeaderChanged
from swarm_ctl.control.geometry import formation_heading
from swarm_ctl.mission import Mission
from swarm_ctl.record.metrics import compute_metrics
from swarm_ctl.sim import SimResult, route_trace, simulate_mission, to_trajectory
from tests.scenarios.conftest import PAPER
from tests.scenarios.test_paper import FIG5, _assert_safe


def _variant(name: str, **target: Any) -> Mission:
    data = yaml.safe_load((PAPER / f"{name}.yaml").read_text())
    data["target"] = {**data["target"], **target}
    return Mission.model_validate(data)


def _circle(speed: float, radius: float, centre: tuple[float, float], duration: float) -> Any:
    omega = speed / radius
    angles = np.arange(0.0, omega * duration + 0.1, math.radians(3.0))
    return [
        {"t": float(a / omega), "position": [centre[0] + radius * math.cos(a),
                                             centre[1] + radius * math.sin(a)]}
        for a in angles
    ]  # fmt: skip


@cache
def _run(name: str, kind: str) -> tuple[Mission, SimResult, dict[str, Any]]:
    if kind == "north":
        mission = _variant(name, velocity=[0.0, 3.0])
    else:  # circle: 5 m/s on a 150 m circle through the paper's target
        mission = _variant(name, position=None, track=_circle(5.0, 150.0, (550.0, 350.0), 320.0))
    result = simulate_mission(mission)
    traj = to_trajectory(result, mission.vehicle_ids())
    trace = route_trace(result)
    metrics = compute_metrics(
        traj, result.params, mission.safety_radius, result.events, legs=result.legs, route=trace
    )
    return mission, result, metrics


@pytest.mark.parametrize("name", sorted(FIG5))
def test_fig5_with_a_target_driving_across_the_approach(name: str) -> None:
    mission, result, metrics = _run(name, "north")
    d = mission.formation.spacing
    assert trace_moved(result) > 500.0  # the target drove 960 m north
    assert metrics["final_formation_error"] <= 0.1 * d
    _assert_safe(metrics, mission.safety_radius)
    (leg,) = metrics["legs"]
    assert leg["formed_at_hold"] and abs(leg["alpha_at_reach_deg"]) < 2.0
    # the line still stands at δ_d to the heading, judged at the target where it is
    lead = result.leader[-1]
    p_lead = result.pos[-1, lead]
    far = result.pos[-1][np.argmax(np.hypot(*(result.pos[-1] - p_lead).T))]
    here = trace_params(result)
    heading = formation_heading(complex(*p_lead), here)
    angle = math.degrees(np.angle(complex(*(far - p_lead)) / heading))
    assert angle == pytest.approx(FIG5[name], abs=1.0)
    # and the leader is with the target, not trailing it
    assert np.hypot(*(p_lead - result.target[-1])) < 0.05 * mission.route[0].reach_radius
    assert [e.reason for e in result.events if isinstance(e, LeaderChanged)] == ["initial"]


def test_fig5a_circling_target_is_tracked_formed() -> None:
    mission, result, metrics = _run("fig5a", "circle")
    (leg,) = metrics["legs"]
    assert leg["formed_at_hold"] and abs(leg["alpha_at_reach_deg"]) < 2.0
    _assert_safe(metrics, mission.safety_radius)
    assert metrics["final_formation_error"] <= 0.05 * mission.formation.spacing
    lead = result.pos[np.arange(result.t.size), result.leader]
    settled = result.t > leg["time_to_hold"] + 20.0
    assert settled.sum() > 100
    assert np.hypot(*(lead - result.target).T)[settled].max() < 1.0


def test_fig5a_second_leg_turns_the_line_without_collision() -> None:
    """Two legs: the fig5a row at (700, 350), then a turn to (700, 800) approached
    northwards; the leader is chosen again, every robot finds a node of the turned
    line, nobody collides while it turns."""
    data = yaml.safe_load((PAPER / "fig5a.yaml").read_text())
    first = data.pop("target")
    data["legs"] = [
        {**first, "hold_time": 5.0},
        {"position": [700, 800], "approach_angle": "90deg", "reach_radius": 25.0},
    ]
    data["simulation"]["duration"] = 420.0
    # at the paper's scale the row takes ~150 s to form (167 s in Fig. 5a from scratch)
    data["flight"]["formation_timeout"] = 300.0
    mission = Mission.model_validate(data)
    result = simulate_mission(mission)
    traj = to_trajectory(result, mission.vehicle_ids())
    metrics = compute_metrics(
        traj, result.params, mission.safety_radius, result.events,
        legs=result.legs, route=route_trace(result),
    )  # fmt: skip
    _assert_safe(metrics, mission.safety_radius)
    assert [leg["formed_at_hold"] for leg in metrics["legs"]] == [True, True]
    assert all(abs(leg["alpha_at_reach_deg"]) < 2.0 for leg in metrics["legs"])
    assert metrics["final_formation_error"] <= 0.1 * mission.formation.spacing
    reached = [e.t for e in result.events if isinstance(e, FormationReached)]
    assert len(reached) == 2 and reached[1] > metrics["legs"][1]["t_start"]
    # the second leg's leader is the robot closest to its target when it began
    t1 = metrics["legs"][1]["t_start"]
    k = int(np.searchsorted(result.t, t1))
    closest = int(np.argmin(np.hypot(*(result.pos[k] - (700.0, 800.0)).T)))
    assert result.leader[-1] == closest


def trace_moved(result: SimResult) -> float:
    return float(np.hypot(*(result.target[-1] - result.target[0])))


def trace_params(result: SimResult) -> Any:
    trace = route_trace(result)
    assert trace is not None
    return trace.at(result.t.size - 1)
