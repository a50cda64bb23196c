"""The route through a mission's legs (swarm_ctl.flight.legs): reached, held, next, done."""

from __future__ import annotations

import math

import numpy as np

from swarm_ctl.control import ControlParams, StepResult
from swarm_ctl.control.target import Constant, Track
from swarm_ctl.flight.legs import LegPlan, Route, route_trace


def _params(target: tuple[float, float]) -> ControlParams:
    return ControlParams(shape="row", spacing=10.0, angle=math.pi / 2, lam=0.5,
                         target=target, approach_angle=0.0, reach_radius=5.0)  # fmt: skip


def _law(error: float, alpha: float = 0.01) -> StepResult:
    return StepResult(np.zeros((2, 2)), {}, np.zeros((2, 2)), np.zeros(2, np.int64),
                      np.zeros(2, np.int8), 0, 0, alpha, error, ())  # fmt: skip


def test_each_leg_is_reached_formed_held_then_the_next_begins() -> None:
    legs = (
        LegPlan(0, _params((100.0, 0.0)), Constant((100.0, 0.0)), 2.0, False),
        LegPlan(1, _params((100.0, 50.0)), Constant((100.0, 50.0)), 1.0, True),
    )
    route = Route(legs, formation_timeout=30.0)
    route.start(10.0)
    far, at_a, at_b = np.array([0.0, 0.0]), np.array([98.0, 0.0]), np.array([100.0, 49.0])
    assert route.update(11.0, _law(math.inf), far, False) is None
    assert route.update(12.0, _law(3.0, 0.02), at_a, False) == "reached"
    assert route.update(13.0, _law(2.0), at_a, False) is None  # not formed yet
    assert route.update(14.0, _law(0.5), at_a, True) == "hold"
    assert route.update(15.0, _law(0.4), at_a, True) is None
    assert route.update(16.0, _law(0.3), at_a, True) == "next"
    assert route.index == 1 and route.leg.keep_leader
    assert route.update(17.0, _law(math.inf), at_b, False) == "reached"
    assert route.update(18.0 + 31.0, _law(4.0), at_b, False) == "hold"  # formation_timeout
    assert route.update(50.0, _law(4.0), at_b, False) == "done"
    assert route.update(51.0, _law(4.0), at_b, False) is None
    first, second = route.summary()
    assert first["t_start"] == 10.0 and first["time_to_target"] == 2.0
    assert first["time_to_formation"] == 4.0 and first["formed_at_hold"] is True
    assert first["alpha_at_reach_deg"] == round(math.degrees(0.02), 4)
    assert first["max_formation_error_held"] == 0.4 and first["duration"] == 6.0
    assert second["t_start"] == 16.0 and second["formed_at_hold"] is False


def test_a_moving_target_is_reached_where_it_is_now() -> None:
    track = Track(times=(0.0, 10.0), points=((0.0, 0.0), (100.0, 0.0)))
    route = Route((LegPlan(0, _params((0.0, 0.0)), track, 5.0, False),), 30.0)
    state = route.target(5.0)
    assert state is not None and state.position.tolist() == [50.0, 0.0]
    assert route.update(5.0, _law(1.0), np.array([0.0, 0.0]), False) is None
    assert route.update(5.0, _law(1.0), np.array([47.0, 0.0]), False) == "reached"
    fixed = Route((LegPlan(0, _params((1.0, 2.0)), Constant((1.0, 2.0)), 5.0, False),), 30.0)
    assert fixed.target(3.0) is None and fixed.target_position(3.0) == (1.0, 2.0)


def test_the_trace_of_a_flight_puts_each_sample_on_its_leg() -> None:
    legs = (
        LegPlan(0, _params((100.0, 0.0)), Constant((100.0, 0.0), (1.0, 0.0)), 2.0, False),
        LegPlan(1, _params((100.0, 50.0)), Constant((100.0, 50.0)), 1.0, False),
    )
    trace = route_trace(legs, [10.0, 20.0], np.array([10.0, 15.0, 20.0, 25.0]))
    assert trace is not None
    assert trace.leg.tolist() == [0, 0, 1, 1]
    assert trace.target.tolist() == [[100.0, 0.0], [105.0, 0.0], [100.0, 50.0], [100.0, 50.0]]
    assert trace.at(1).target == (105.0, 0.0)
    one = (LegPlan(0, _params((1.0, 2.0)), Constant((1.0, 2.0)), 5.0, False),)
    assert route_trace(one, [0.0], np.array([0.0, 1.0])) is None
