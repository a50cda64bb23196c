"""The controller's estimate: reported states pass through, an estimator reset re-anchors
(the law sees the vehicle glide to its new place, not jump), stale samples and
flyable motion are never taken for a reset; vectorised over the swarm."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_ctl.control.estimator import REANCHOR_TIME, RESET_GATE, VehicleEstimate

DT = 0.05


def _flying(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(steps, n, 2) positions and velocities of vehicles turning at up to 3 m/s², with
    0.3 m of correlated position noise on top."""
    rng = np.random.default_rng(seed)
    steps = 400
    acc = rng.uniform(-3.0, 3.0, (n, 2))
    vel = np.zeros((steps, n, 2))
    truth = np.zeros((steps, n, 2))
    noise = np.zeros((steps, n, 2))
    noise[0] = 0.3 * rng.standard_normal((n, 2))
    phi = math.exp(-DT / 5.0)
    for k in range(1, steps):
        if k % 80 == 0:
            acc = rng.uniform(-3.0, 3.0, (n, 2))
        vel[k] = np.clip(vel[k - 1] + acc * DT, -8.0, 8.0)
        truth[k] = truth[k - 1] + vel[k] * DT
        shock = 0.3 * math.sqrt(1 - phi * phi) * rng.standard_normal((n, 2))
        noise[k] = phi * noise[k - 1] + shock
    return truth + noise, vel


def test_without_resets_the_reports_pass_through_unchanged() -> None:
    pos, vel = _flying(50)
    est = VehicleEstimate(max_accel=4.0)
    for k in range(pos.shape[0]):
        seen, seen_vel = est.update(k * DT, pos[k], vel[k])
        assert np.array_equal(seen, pos[k]) and np.array_equal(seen_vel, vel[k])
    assert not est.resets.any()


def test_a_reset_re_anchors_instead_of_yanking() -> None:
    """A 2 m jump of one hovering vehicle's report: the law's view moves by nothing at
    once and then fades to the new position with REANCHOR_TIME; the velocity is left
    alone and the reset is counted."""
    est = VehicleEstimate(max_accel=4.0)
    pos = np.zeros((3, 2))
    vel = np.zeros((3, 2))
    for k in range(10):
        est.update(k * DT, pos, vel)
    jumped = pos.copy()
    jumped[1] = (2.0, 0.0)
    seen, seen_vel = est.update(10 * DT, jumped, vel)
    assert np.allclose(seen, 0.0) and np.array_equal(seen_vel, vel)
    assert est.resets.tolist() == [0, 1, 0]
    t = 10 * DT
    for k in range(11, 11 + round(REANCHOR_TIME / DT)):
        t = k * DT
        seen, _ = est.update(t, jumped, vel)
    assert seen[1, 0] == pytest.approx(2.0 * (1 - math.exp(-(t - 10 * DT) / REANCHOR_TIME)))
    for k in range(300):  # 15 s more: the offset is gone
        seen, _ = est.update(t + (k + 1) * DT, jumped, vel)
    assert seen[1, 0] == pytest.approx(2.0, abs=1e-3)
    assert np.array_equal(seen[[0, 2]], pos[[0, 2]])


def test_stale_samples_and_flyable_motion_are_not_resets() -> None:
    """A report repeated while no new sample came (same stamp) is no evidence; after a
    1 s gap a vehicle that braked hard is where it could have flown."""
    est = VehicleEstimate(max_accel=4.0)
    pos, vel = np.zeros((1, 2)), np.array([[8.0, 0.0]])
    est.update(0.0, pos, vel, stamp=np.array([0.0]))
    for k in range(1, 20):  # nothing new for 1 s: the same sample every tick
        est.update(k * DT, pos, vel, stamp=np.array([0.0]))
    # braked at 4 m/s² for the whole second: 8·1 − ½·4·1² = 6 m from the last sample
    seen, _ = est.update(1.0, np.array([[6.0, 0.0]]), np.array([[4.0, 0.0]]), np.array([1.0]))
    assert not est.resets.any() and seen[0, 0] == 6.0
    # the same 6 m without a gap to explain it is a reset
    est.update(1.05, np.array([[6.2 + RESET_GATE + 6.0, 0.0]]), np.array([[4.0, 0.0]]))
    assert est.resets.tolist() == [1]


def test_resets_are_found_among_many_vehicles_at_once() -> None:
    """1000 noisy flying vehicles, 2 m resets on 37 of them at one tick: exactly those."""
    pos, vel = _flying(1000, seed=5)
    est = VehicleEstimate(max_accel=4.0)
    rng = np.random.default_rng(9)
    hit = rng.choice(1000, 37, replace=False)
    angle = rng.uniform(0, 2 * math.pi, 37)
    offset = np.zeros((1000, 2))
    for k in range(pos.shape[0]):
        if k == 200:
            offset[hit] = 2.0 * np.column_stack([np.cos(angle), np.sin(angle)])
        est.update(k * DT, pos[k] + offset, vel[k])
    assert sorted(np.flatnonzero(est.resets).tolist()) == sorted(hit.tolist())
    assert est.resets.max() == 1


def test_a_first_sample_and_a_rebooted_clock_are_no_resets() -> None:
    """A vehicle never heard (stamp NaN) whose first sample arrives far from anything,
    and one whose clock starts again from zero (a reboot) somewhere else: both are
    taken as they are, neither counts as a reset."""
    est = VehicleEstimate(max_accel=4.0)
    pos = np.array([[np.nan, np.nan], [0.0, 0.0]])
    vel = np.zeros((2, 2))
    est.update(0.0, pos, vel, stamp=np.array([np.nan, 100.0]))
    later = np.array([[50.0, 50.0], [30.0, 0.0]])
    seen, _ = est.update(0.05, later, vel, stamp=np.array([3.0, 0.5]))  # 100 s → 0.5 s
    assert np.array_equal(seen, later) and not est.resets.any()
    seen, _ = est.update(0.1, later + 0.01, vel, stamp=np.array([3.05, 0.55]))
    assert np.array_equal(seen, later + 0.01) and not est.resets.any()
