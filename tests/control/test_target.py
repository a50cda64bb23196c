"""The target over time (swarm_ctl.control.target) and the law's use of its velocity."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import pytest

from swarm_ctl.control import Controller, ControlParams
from swarm_ctl.control.leader import LeaderMemory, hand_over
from swarm_ctl.control.reference import reference_law
from swarm_ctl.control.target import Constant, TargetState, Track, target_state

Params = Callable[..., ControlParams]


def test_track_is_piecewise_linear_and_waits_at_its_ends() -> None:
    track = Track(times=(5.0, 15.0, 25.0), points=((0.0, 0.0), (100.0, 0.0), (100.0, 50.0)))
    assert track.moving
    before = track.state(0.0)
    assert before.position.tolist() == [0.0, 0.0] and before.velocity.tolist() == [0.0, 0.0]
    mid = track.state(10.0)
    assert mid.position.tolist() == [50.0, 0.0] and mid.velocity.tolist() == [10.0, 0.0]
    turn = track.state(20.0)
    assert turn.position.tolist() == [100.0, 25.0] and turn.velocity.tolist() == [0.0, 5.0]
    after = track.state(99.0)
    assert after.position.tolist() == [100.0, 50.0] and after.velocity.tolist() == [0.0, 0.0]
    assert track.speeds().tolist() == [10.0, 5.0]
    with pytest.raises(ValueError, match="increase"):
        Track(times=(0.0, 0.0), points=((0.0, 0.0), (1.0, 0.0)))


def test_constant_velocity_from_the_leg_start_and_zero_is_fixed() -> None:
    moving = Constant((10.0, 0.0), (2.0, -1.0))
    assert moving.moving and moving.state(3.0).position.tolist() == [16.0, -3.0]
    assert not Constant((10.0, 0.0)).moving
    assert not Track(times=(0.0,), points=((1.0, 1.0),)).moving


def _states(seed: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    pos = rng.uniform((0, 0), (600, 600), (n, 2))
    vel = rng.normal(0.0, 3.0, (n, 2))
    return pos, vel, np.ones(n, bool)


def test_velocity_zero_is_the_paper_law_bit_for_bit(params: Params) -> None:
    p = params()
    pos, vel, active = _states(1, 9)
    ctrl = Controller(p)
    fixed, _ = ctrl.step(ctrl.initial_memory(), pos, vel, active, 0.0)
    given, _ = ctrl.step(ctrl.initial_memory(), pos, vel, active, 0.0, target_state(p.target))
    assert np.array_equal(fixed.u, given.u) and fixed.alpha == given.alpha


@pytest.mark.parametrize("seed", range(4))
def test_moving_target_matches_the_per_vehicle_loop(params: Params, seed: int) -> None:
    pos, vel, active = _states(seed, 11)
    aim, vt = (420.0 + seed, 310.0), (3.0, -4.0)
    ctrl = Controller(params())
    res, _ = ctrl.step(ctrl.initial_memory(), pos, vel, active, 0.0, target_state(aim, vt))
    p = dataclasses.replace(params(), target=aim)
    rows = [tuple(q) for q in pos]
    ref = reference_law(p, rows, [tuple(q) for q in vel], active.tolist(), res.leader, vt)
    np.testing.assert_allclose(res.u, np.array(ref), rtol=1e-7, atol=1e-7)


def test_a_leader_moving_with_the_target_at_it_feels_no_pull(params: Params) -> None:
    """Feed-forward: at the target and at its velocity the leader's terms vanish, so it
    stays with it; the paper's damping of v_l alone would brake it (and it trails)."""
    p = params()
    vt = np.array([4.0, 1.0])
    pos = np.array([p.target, (p.target[0] - 60.0, p.target[1] - 200.0)])
    vel = np.array([vt, vt])
    ctrl = Controller(p)
    res, _ = ctrl.step(
        ctrl.initial_memory(), pos, vel, np.ones(2, bool), 0.0,
        TargetState(np.array(p.target), vt),
    )  # fmt: skip
    assert res.leader == 0
    np.testing.assert_allclose(res.terms["target"][0], 0.0, atol=1e-12)
    still, _ = ctrl.step(ctrl.initial_memory(), pos, vel, np.ones(2, bool), 0.0)
    assert np.hypot(*still.terms["target"][0]) == pytest.approx(p.k_damp_target * np.hypot(*vt))


def test_a_new_leg_chooses_the_robot_closest_to_its_target_unless_kept() -> None:
    z = np.array([0j, 100 + 0j, 200 + 0j])
    active = np.ones(3, bool)
    mem = LeaderMemory(leader=0)
    new, events = hand_over(mem, z, active, 5.0, (210.0, 0.0), keep=False)
    assert new.leader == 2 and events[0].reason == "leg" and events[0].old == 0
    kept, events = hand_over(mem, z, active, 5.0, (210.0, 0.0), keep=True)
    assert kept.leader == 0 and events == () and kept.since == 5.0
    same, events = hand_over(mem, z, active, 5.0, (-5.0, 0.0), keep=False)
    assert same.leader == 0 and events == ()
