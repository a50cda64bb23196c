"""The Smith predictor against a lagging, delayed point mass it does not see inside."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_ctl.flight.predict import MAX_DELAY, Predictor


def test_without_delay_it_is_the_lag_free_position() -> None:
    p = Predictor(tau=0.25, dt=0.05)
    pos, vel = np.array([[1.0, 2.0]]), np.array([[4.0, -2.0]])
    np.testing.assert_allclose(p.predict(pos, vel), [[2.0, 1.5]])
    np.testing.assert_allclose(p.predict(pos, None), pos)


def test_unknown_velocity_and_delay_count_as_zero() -> None:
    p = Predictor(tau=0.25, dt=0.05)
    pos = np.array([[1.0, 2.0], [0.0, 0.0]])
    vel = np.array([[np.nan, np.nan], [1.0, 0.0]])
    out = p.predict(pos, vel, np.array([np.nan, 0.1]))
    np.testing.assert_allclose(out, [[1.0, 2.0], [0.35, 0.0]])  # no history: at v


@pytest.mark.parametrize(("up", "down"), [(0, 0), (3, 3), (2, 5), (7, 1)])
def test_predicts_a_delayed_lagging_vehicle_exactly(up: int, down: int) -> None:
    """A vehicle follows setpoints that arrive ``up`` periods late with a first-order lag,
    and its state reaches us ``down`` periods late. What the predictor says at each tick
    is where the vehicle's lag-free position z + τ·v will be when the setpoint sent now
    arrives (exact: the lag is integrated exactly over each held setpoint)."""
    tau, dt, n = 0.25, 0.05, 3
    rng = np.random.default_rng(7)
    commands = rng.normal(0.0, 3.0, (200, n, 2))
    decay = math.exp(-dt / tau)
    z, v = np.zeros((n, 2)), np.zeros((n, 2))
    truth = []  # (z, v) at the start of every period
    for k in range(200):
        truth.append((z.copy(), v.copy()))
        c = commands[k - up] if k >= up else np.zeros((n, 2))
        gap = v - c
        z = z + c * dt + gap * tau * (1.0 - decay)
        v = c + gap * decay
    pred = Predictor(tau, dt)
    delay = np.full(n, (up + down) * dt)
    for k in range(1, 200 - up):
        pred.record(commands[k - 1] if k >= 1 else np.zeros((n, 2)))
        if k < down or k < up + down + 1:
            continue
        z_seen, v_seen = truth[k - down]
        guess = pred.predict(z_seen, v_seen, delay)
        z_then, v_then = truth[k + up]
        np.testing.assert_allclose(guess, z_then + tau * v_then, atol=1e-9)


def test_delays_are_capped() -> None:
    p = Predictor(tau=0.0, dt=0.1)
    for _ in range(100):
        p.record(np.array([[1.0, 0.0]]))
    out = p.predict(np.zeros((1, 2)), np.zeros((1, 2)), np.array([60.0]))
    np.testing.assert_allclose(out, [[MAX_DELAY, 0.0]])


def test_travel_is_the_sum_of_the_setpoints_sent_past_the_ring_wrap() -> None:
    """Long after the record has wrapped round, the travel over each vehicle's delay is
    the plain sum of the setpoints sent in its last periods (the part-period at the next
    older one), also beyond the record."""
    dt, rng = 0.05, np.random.default_rng(3)
    p, sent = Predictor(0.0, dt), []
    for _ in range(500):  # ~8 times round the ring
        v = rng.normal(size=(4, 2)) * 5.0
        p.record(v)
        sent.append(v)
    delay = np.array([0.0, 0.37, 2.0, MAX_DELAY])
    pos, vel = np.zeros((4, 2)), rng.normal(size=(4, 2))
    kept = sent[-p._slots :][::-1]  # newest first, what the record holds
    want = np.zeros((4, 2))
    for i, d in enumerate(delay):
        whole = min(int(d / dt), len(kept))
        want[i] = sum((kept[k][i] for k in range(whole)), np.zeros(2)) * dt
        want[i] += (d / dt - whole) * kept[min(whole, len(kept) - 1)][i] * dt
    np.testing.assert_allclose(p.predict(pos, vel, delay), want, atol=1e-9)
