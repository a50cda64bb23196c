"""The flight's time base: one rate from the vehicles' measured rates (or a refusal in
one line), and the in-flight follower, on synthetic measurements."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_ctl.clock import VehicleClock
from swarm_ctl.flight import timebase
from swarm_ctl.flight.timebase import ClockError, Expected, Follower, settle
from swarm_ctl.mavlink.clock_rate import StampLog


def test_agreeing_vehicles_snap_to_the_named_rate_they_cannot_be_told_from() -> None:
    base = settle(np.array([4.9995, 4.9974, 4.9976]), np.full(3, 0.003), [1, 2, 3],
                  Expected(5.0, "--sitl-speed 5"))  # fmt: skip
    assert base.speed == 5.0
    assert base.measured == pytest.approx(4.9976)
    assert base.rates == {1: 4.9995, 2: 4.9974, 3: 4.9976}
    assert base.fields()["rates"] == {"1": 4.9995, "2": 4.9974, "3": 4.9976}


def test_a_rate_clearly_off_the_named_one_is_flown_as_measured() -> None:
    """PX4 SIH's lockstep loop reaches 0.988 of real time: that is the rate flown."""
    base = settle(np.array([0.9884, 0.9881]), np.full(2, 0.0004), [1, 2],
                  Expected(1.0, "--sitl-speed 1 (the default)"))  # fmt: skip
    assert base.speed == 0.9882


def test_without_a_named_rate_a_round_one_is_taken_only_when_indistinguishable() -> None:
    assert settle(np.array([2.4993]), np.array([0.002]), [1], None).speed == 2.5
    assert settle(np.array([1.0004]), np.array([0.0005]), [1], None).speed == 1.0
    assert settle(np.array([3.3333]), np.array([0.001]), [1], None).speed == 3.333


def test_disagreeing_clocks_are_refused_naming_each_group() -> None:
    with pytest.raises(ClockError) as err:
        settle(np.array([1.0, 3.0, 3.002, 1.001]), np.full(4, 1e-3), [1, 2, 3, 4], None)
    assert str(err.value) == (
        "the vehicles' clocks disagree (vehicle seconds per wall second, from their "
        "LOCAL_POSITION_NED time_boot_ms): vehicles 1, 4 at 1.00×, vehicles 2, 3 at 3.00×; "
        "one formation needs one time base"
    )
    # 4.9 % apart still share a time base
    assert settle(np.array([1.0, 1.049]), np.full(2, 1e-3), [1, 2], None).speed > 0


def test_a_named_rate_the_vehicles_miss_is_refused() -> None:
    with pytest.raises(ClockError, match=r"run at 1\.00× wall time \(vehicles 1-3, 7, "):
        settle(np.ones(4), np.full(4, 1e-3), [1, 2, 3, 7], Expected(2.0, "--sitl-speed 2"))
    # PX4 SIH at factor 5 reaches about 4.75: within EXPECT_TOLERANCE of 5
    assert settle(np.array([4.75]), np.array([1e-3]), [1], Expected(5.0, "x")).speed == 4.75


def test_ids_and_rates_read_as_people_write_them() -> None:
    assert timebase.id_text([3]) == "vehicle 3"
    assert timebase.id_text([7, 1, 2, 3, 5, 6]) == "vehicles 1-3, 5-7"
    assert timebase.id_text([4, 2, 1]) == "vehicles 1, 2, 4"
    assert timebase.rate_text(0.9884) == "0.99×" and timebase.rate_text(12.34) == "12.3×"


def stream(log: StampLog, rates: list[float], t0: float, t1: float, boot: list[float]) -> None:
    """Every vehicle stamps 40 samples a wall second at its rate (continuing ``boot``)."""
    for wall in np.arange(t0, t1, 0.025):
        for i, rate in enumerate(rates):
            boot[i] += rate * 0.025
            log.add(i, float(wall), boot[i])


def test_the_follower_moves_the_clock_only_on_a_lasting_change() -> None:
    log = StampLog(3)
    clock = VehicleClock(4.0)
    follower = Follower(clock, log, [11, 12, 13])
    rows = np.ones(3, bool)
    boot = [10.0, 20.0, 30.0]
    stream(log, [4.0] * 3, 0.0, 4.0, boot)
    assert follower.check(4.0, rows) == []  # on the rate: nothing
    stream(log, [2.5] * 3, 4.0, 5.0, boot)  # the simulator falls behind for good
    assert follower.check(5.0, rows) == [] and follower.off == 0  # a blend: not a look
    stream(log, [2.5] * 3, 5.0, 7.0, boot)
    assert follower.check(7.0, rows) == [] and clock.speed == 4.0  # once off: wait
    stream(log, [2.5] * 3, 7.0, 8.0, boot)
    ((kind, fields),) = follower.check(8.0, rows)
    assert kind == "clock_rate" and clock.speed == 2.5
    assert fields["reason"] == "drift" and fields["previous"] == 4.0
    assert fields["rates"] == {"11": 2.5, "12": 2.5, "13": 2.5}
    stream(log, [2.5] * 3, 8.0, 11.0, boot)
    assert follower.check(11.0, rows) == []


def test_the_follower_reports_vehicles_that_stop_agreeing_once_and_follows_the_median() -> None:
    log = StampLog(3)
    clock = VehicleClock(1.0)
    follower = Follower(clock, log, [1, 2, 3])
    rows = np.ones(3, bool)
    boot = [0.0, 0.0, 0.0]
    stream(log, [1.0, 1.0, 1.3], 0.0, 4.0, boot)
    ((kind, fields),) = follower.check(4.0, rows)
    assert kind == "clock_disagree"
    assert fields["message"] == (
        "the vehicles' clocks disagree: vehicles 1, 2 at 1.00×, vehicle 3 at 1.30×; "
        "following their median"
    )
    stream(log, [1.0, 1.0, 1.3], 4.0, 6.0, boot)
    assert follower.check(6.0, rows) == [] and clock.speed == 1.0  # said once; median is 1
    assert follower.check(6.0, np.array([True, True, False])) == []  # vehicle 3 left
    stream(log, [1.0, 1.0, 1.3], 6.0, 8.0, boot)
    assert follower.check(8.0, rows)[0][0] == "clock_disagree"  # a new episode
