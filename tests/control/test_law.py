"""Eq. 21, saturation, the velocity-setpoint rule, dropped vehicles, and the oracle."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from swarm_ctl.control import (
    FORMATION_DWELL,
    TERMS,
    Circle,
    Controller,
    ControlParams,
    FormationReached,
    Polyline,
    saturate,
    step,
    velocity_setpoint,
)
from swarm_ctl.control.fields import DENSE_MAX
from swarm_ctl.control.params import Obstacle
from swarm_ctl.control.reference import reference_law

Params = Callable[..., ControlParams]  # the ``params`` fixture
Points = Callable[..., np.ndarray]  # the ``xy`` fixture


def test_velocity_setpoint_integrates_and_saturates(params: Params) -> None:
    p = params(max_speed=15.0, max_accel=50.0)
    v = velocity_setpoint(np.array([[1.0, 0.0]]), np.array([[10.0, 0.0]]), 0.1, p)
    np.testing.assert_allclose(v, [[2.0, 0.0]])  # v + u·dt
    v = velocity_setpoint(np.array([[0.0, 0.0]]), np.array([[0.0, 1000.0]]), 0.1, p)
    np.testing.assert_allclose(v, [[0.0, 5.0]])  # |u| capped at 50 first
    v = velocity_setpoint(np.array([[14.0, 0.0]]), np.array([[50.0, 0.0]]), 0.1, p)
    np.testing.assert_allclose(v, [[15.0, 0.0]])  # |v| capped at 15


def test_saturate_keeps_direction() -> None:
    out = saturate(np.array([[30.0, 40.0], [0.3, 0.4]]), 5.0)
    np.testing.assert_allclose(out, [[3.0, 4.0], [0.3, 0.4]])


def test_leader_u_is_target_plus_orientation_and_feels_no_repulsion(
    params: Params, xy: Points
) -> None:
    p = params(target=(700.0, 350.0))
    pos = xy((600, 360), (600, 380))  # 20 m apart: deep inside r_r
    res, _ = step(p, Controller(p).initial_memory(), pos, np.zeros((2, 2)), np.ones(2, bool), 0.0)
    assert res.leader == 0
    terms = res.terms
    assert set(terms) == set(TERMS)
    assert "gravity" not in terms  # a Mapping: unknown names are absent, not an error
    np.testing.assert_allclose(terms["repulsion"][0], 0.0)
    assert terms["repulsion"][1][1] > 0  # the follower is pushed away (north)
    expected = terms["target"][0] + terms["orientation"][0]
    np.testing.assert_allclose(res.u[0], expected)
    # target: k_l1 = 9 toward the target; orientation: −0.6·(0, 10)
    np.testing.assert_allclose(terms["orientation"][0], [0.0, -6.0])
    d = np.array([100.0, -10.0]) / math.hypot(100, 10)
    np.testing.assert_allclose(terms["target"][0], 9 * d)


def test_u_is_saturated_and_terms_sum_to_unsaturated_total(params: Params, xy: Points) -> None:
    p = params(target=(700.0, 350.0), obstacles=(Circle((600.0, 400.0), 10.0),))
    pos = xy((600, 350), (600, 380), (590, 420), (100, 100))
    vel = np.array([[1.0, 0.0], [0.0, 2.0], [1.0, 1.0], [0.0, 0.0]])
    res, _ = step(p, Controller(p).initial_memory(), pos, vel, np.ones(4, bool), 0.0)
    total = np.sum([res.terms[name] for name in TERMS], axis=0)
    norms = np.hypot(res.u[:, 0], res.u[:, 1])
    assert norms.max() <= p.max_accel + 1e-9
    for i in range(4):
        if math.hypot(*total[i]) <= p.max_accel:
            np.testing.assert_allclose(res.u[i], total[i], atol=1e-9)
        else:
            assert norms[i] == pytest.approx(p.max_accel)
            np.testing.assert_allclose(res.u[i] / norms[i], total[i] / math.hypot(*total[i]))


def test_dropped_vehicle_gets_zero_takes_no_node_but_still_repels(
    params: Params, xy: Points
) -> None:
    p = params(target=(700.0, 350.0))
    pos = xy((600, 350), (600, 380), (600, 410))
    active = np.array([True, False, True])
    ctrl = Controller(p)
    res, _ = ctrl.step(ctrl.initial_memory(), pos, np.zeros((3, 2)), active, 0.0)
    np.testing.assert_allclose(res.u[1], 0.0)
    assert res.nodes.shape == (2, 2) and res.branch[1] == -1
    assert res.terms["repulsion"][2][1] > 0  # robot 2 is still pushed away from robot 1


def test_unknown_positions_are_ignored(params: Params, xy: Points) -> None:
    p = params(target=(700.0, 350.0))
    pos = xy((600, 350), (np.nan, np.nan), (600, 410))
    ctrl = Controller(p)
    res, _ = ctrl.step(ctrl.initial_memory(), pos, np.zeros((3, 2)), np.ones(3, bool), 0.0)
    assert np.isfinite(res.u).all()
    np.testing.assert_allclose(res.u[1], 0.0)
    assert res.nodes.shape == (2, 2)


def test_formation_reached_once_every_node_has_been_taken_for_the_dwell(
    params: Params, xy: Points
) -> None:
    p = params(target=(700.0, 350.0))
    ctrl = Controller(p)
    nodes_pos = xy((400, 350), (400, 410), (400, 470))
    still, every = np.zeros((3, 2)), np.ones(3, bool)
    res, mem = ctrl.step(ctrl.initial_memory(), nodes_pos, still, every, 0.0)
    assert res.formation_error == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(res.nodes, nodes_pos, atol=1e-9)
    assert res.node_of.tolist() == [0, 1, 2]
    assert not mem.formed  # within tolerance, not yet for long enough
    assert not any(isinstance(e, FormationReached) for e in res.events)
    res, mem = ctrl.step(mem, nodes_pos, still, every, FORMATION_DWELL - 0.05)
    assert not mem.formed
    res, mem = ctrl.step(mem, nodes_pos, still, every, FORMATION_DWELL)
    assert mem.formed and res.events == (FormationReached(FORMATION_DWELL),)


def test_passing_through_the_nodes_is_not_a_formation(params: Params, xy: Points) -> None:
    """A line that is within tolerance for a moment (robots braking through their
    nodes) and then out again never reports reached: the dwell restarts."""
    p = params(target=(700.0, 350.0))
    ctrl = Controller(p)
    on = xy((400, 350), (400, 410), (400, 470))
    off = xy((400, 350), (400, 410), (400, 480))  # 10 m out: beyond 0.1·d = 6 m
    still, every = np.zeros((3, 2)), np.ones(3, bool)
    mem = ctrl.initial_memory()
    events = []
    for k, pos in enumerate([on] * 30 + [off] + [on] * 30):  # 1.5 s, out, 1.5 s
        res, mem = ctrl.step(mem, pos, still, every, k * 0.05)
        events += res.events
    assert not mem.formed and not any(isinstance(e, FormationReached) for e in events)


def _random_states(
    seed: int, n: int, obstacles: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[Obstacle, ...]]:
    rng = np.random.default_rng(seed)
    pos = rng.uniform((0, 100), (400, 600), (n, 2))
    vel = rng.normal(0, 4, (n, 2))
    active = rng.uniform(size=n) > 0.15
    active[np.argmin(np.hypot(pos[:, 0] - 700, pos[:, 1] - 350))] = True
    obs: tuple[Obstacle, ...] = (
        (Circle((200.0, 300.0), 20.0), Polyline(((250.0, 200.0), (300.0, 260.0), (250.0, 320.0))))
        if obstacles
        else ()
    )
    return pos, vel, active, obs


@pytest.mark.parametrize("shape", ["row", "centred"])
@pytest.mark.parametrize("seed", range(12))
def test_compiled_step_matches_the_per_vehicle_loop(params: Params, shape: str, seed: int) -> None:
    n = 7 + 9 * (seed % 4)  # 7 … 34: the all-pairs path; the grid path is below
    pos, vel, active, obs = _random_states(seed, n, obstacles=seed % 2 == 0)
    damping = "radial" if seed % 3 == 0 else "relative"
    p = params(shape=shape, target=(700.0, 350.0), obstacles=obs, repulsion_damping=damping)
    ctrl = Controller(p)
    res, _ = ctrl.step(ctrl.initial_memory(), pos, vel, active, 0.0)
    ref = reference_law(
        p, [tuple(q) for q in pos], [tuple(q) for q in vel], active.tolist(), res.leader
    )
    np.testing.assert_allclose(res.u, np.array(ref), rtol=1e-7, atol=1e-7)


@pytest.mark.parametrize("damping", ["relative", "radial"])
def test_compiled_step_matches_the_loop_on_the_grid_path(params: Params, damping: str) -> None:
    pos, vel, active, obs = _random_states(99, DENSE_MAX + 40, obstacles=True)
    p = params(target=(700.0, 350.0), obstacles=obs, repulsion_damping=damping)
    ctrl = Controller(p)
    res, _ = ctrl.step(ctrl.initial_memory(), pos, vel, active, 0.0)
    ref = reference_law(
        p, [tuple(q) for q in pos], [tuple(q) for q in vel], active.tolist(), res.leader
    )
    np.testing.assert_allclose(res.u, np.array(ref), rtol=1e-7, atol=1e-7)


def test_bad_shape_or_damping_is_rejected_early(params: Params) -> None:
    with pytest.raises(ValueError, match="unknown formation shape"):
        Controller(params(shape="vee"))
    with pytest.raises(ValueError, match="repulsion_damping"):
        Controller(params(repulsion_damping="sticky"))
