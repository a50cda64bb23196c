"""The controller's vehicle clock: a change of rate keeps time continuous."""

from __future__ import annotations

import time

import pytest

from swarm_ctl.clock import VehicleClock


def test_a_change_of_speed_keeps_time_continuous_and_changes_only_its_rate() -> None:
    clock = VehicleClock(1.0)
    before = clock.now()
    at = clock.set_speed(5.0)
    after = clock.now()
    assert before <= at <= after < at + 0.01  # no jump
    w0, t0 = time.monotonic(), clock.now()
    deadline = w0 + 0.05
    while time.monotonic() < deadline:  # a measured 50 ms of wall time
        pass
    w1, t1 = time.monotonic(), clock.now()
    assert (t1 - t0) / (w1 - w0) == pytest.approx(5.0, rel=0.02)
    assert clock.wall(5.0) == 1.0


@pytest.mark.parametrize("speed", [0.0, -1.0, float("nan")])
def test_a_clock_never_stops_or_runs_backwards(speed: float) -> None:
    with pytest.raises(ValueError, match="positive"):
        VehicleClock(speed)
    with pytest.raises(ValueError, match="positive"):
        VehicleClock().set_speed(speed)
