"""The flight's time base: the vehicles' clock rate, measured before arming, followed after.

The controller flies in the vehicles' time (:class:`~swarm_ctl.clock.VehicleClock`): its
control period, every timeout, the hold time and the formation timeout are vehicle
seconds. How many vehicle seconds a wall second holds is what the vehicles' own stamps
say (:mod:`swarm_ctl.mavlink.clock_rate`): 1 for aircraft, S for the stub at ``--speed S``,
about S for PX4 SITL with ``PX4_SIM_SPEED_FACTOR=S`` (SIH's lockstep loop falls a little
short: 0.98-0.99 at 1, 1.94-1.95 at 2, 4.75 at 5 measured here). Nothing the controller
is told can replace the measurement, so:

- :func:`settle`, before anything arms: vehicles whose rates differ by more than
  :data:`AGREE_TOLERANCE` cannot share one time base, and a rate the operator named
  (``--sitl-speed``) must be met within :data:`EXPECT_TOLERANCE`; otherwise the flight is
  refused in one line naming the vehicles and their rates. The clock then runs at the
  measured rate, or at the named (or a round) rate when the measurement cannot tell them
  apart (:data:`SNAP`).
- :class:`Follower`, in flight: a fleet rate off the clock's by more than
  :data:`AGREE_TOLERANCE` on :data:`DRIFT_CHECKS` looks in a row (a stub or a host that
  lags, a simulator that cannot keep up) moves the clock to it. A look counts only when
  it is precise (:data:`FOLLOW_PRECISION`): a window across the change itself is not, so
  the clock moves once, to the new rate, about FOLLOW_WINDOW + DRIFT_CHECKS looks after
  the change. Vehicles that stop agreeing are reported; the clock follows their median.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_ctl.clock import VehicleClock, sleep_after_poll
from swarm_ctl.mavlink.clock_rate import ClockRates, StampLog
from swarm_ctl.mavlink.fleet import BoolArray, FloatArray

AGREE_TOLERANCE = 0.05  # relative spread of the vehicles' rates one time base can serve
#: how close a named rate must be met: PX4 SIH's lockstep reaches ~0.95 of its factor
EXPECT_TOLERANCE = 0.10
SNAP = 0.003  # relative: a measurement this close (or within 3 σ) to a round rate is that rate
MIN_SPAN = 1.5  # wall s of samples behind an estimate
MIN_SAMPLES = 16  # samples behind an estimate
PRECISION = 0.005  # relative standard error bring-up waits for (then takes what it has)
MEASURE_WAIT = 10.0  # wall s a vehicle may take to be timed that well
FOLLOW_PERIOD = 1.0  # wall s between two looks in flight
FOLLOW_WINDOW = 2.0  # wall s of samples a look in flight uses (bring-up: all it has)
#: a look in flight counts only this precise: a window across a change of rate is not
FOLLOW_PRECISION = 0.01
DRIFT_CHECKS = 2  # precise looks in a row off by more than AGREE_TOLERANCE: the clock moves
SOURCE = "LOCAL_POSITION_NED time_boot_ms"


class ClockError(Exception):
    """The vehicles' clocks cannot give the flight one time base; one line says why."""


@dataclass(frozen=True)
class Expected:
    """A rate the operator named, and how (for the refusal): ``--sitl-speed 5``."""

    rate: float
    source: str


@dataclass(frozen=True)
class TimeBase:
    """What the clock will run at (``speed``), from what was measured."""

    speed: float
    measured: float  # the median of the vehicles' rates
    sigma: float  # the vehicles' median standard error
    rates: dict[int, float]  # vehicle id → its rate
    window: float = math.nan  # wall s of samples behind the rates (the median vehicle's)

    def fields(self) -> dict[str, Any]:
        """The ``clock_rate`` event's fields (JSON: vehicle ids as keys)."""
        return {
            "speed": self.speed,
            "measured": round(self.measured, 5),
            "sigma": round(self.sigma, 5),
            "rates": {str(v): round(r, 5) for v, r in self.rates.items()},
            "window": round(self.window, 2),
            "source": SOURCE,
        }


def rate_text(rate: float) -> str:
    """``1.00×``, ``4.75×``, ``12.3×`` (the events keep every digit)."""
    return f"{rate:.2f}×" if rate < 10 else f"{rate:.1f}×"


def id_text(ids: Sequence[int]) -> str:
    """``vehicle 3`` or ``vehicles 1-3, 7``."""
    ordered = sorted(ids)
    runs: list[list[int]] = []
    for v in ordered:
        if runs and v == runs[-1][-1] + 1:
            runs[-1].append(v)
        else:
            runs.append([v])
    text = ", ".join(f"{r[0]}-{r[-1]}" if len(r) > 2 else ", ".join(map(str, r)) for r in runs)
    return f"vehicle{'s' if len(ordered) > 1 else ''} {text}"


def groups_text(rates: FloatArray, ids: Sequence[int]) -> str:
    """Vehicles of about one rate together, slowest first: ``vehicle 1 at 1.00×,
    vehicles 2, 3 at 3.00×``."""
    order = np.argsort(rates, kind="stable")
    groups: list[list[int]] = []
    for k in order:
        if not groups or rates[k] > rates[groups[-1][0]] * (1 + AGREE_TOLERANCE / 2):
            groups.append([])
        groups[-1].append(int(k))
    return ", ".join(
        f"{id_text([ids[k] for k in g])} at {rate_text(float(np.median(rates[g])))}" for g in groups
    )


def snap(measured: float, sigma: float, nominal: float | None) -> float:
    """The rate to run at: ``nominal`` (else ``measured`` to two significant digits)
    when the measurement cannot tell it apart, else the measurement (4 digits)."""
    candidate = nominal if nominal is not None else float(f"{measured:.2g}")
    if abs(measured - candidate) <= max(3 * sigma, SNAP * candidate):
        return candidate
    return float(f"{measured:.4g}")


def settle(
    rates: FloatArray,
    sigmas: FloatArray,
    ids: Sequence[int],
    expected: Expected | None,
    window: float = math.nan,
) -> TimeBase:
    """One time base for vehicles ``ids`` of these measured rates (over ``window`` wall
    seconds of samples), or :class:`ClockError`."""
    if not len(ids):
        raise ValueError("no vehicle to time")
    low, high = float(rates.min()), float(rates.max())
    if high > low * (1 + AGREE_TOLERANCE):
        raise ClockError(
            "the vehicles' clocks disagree (vehicle seconds per wall second, from their "
            f"{SOURCE}): {groups_text(rates, ids)}; one formation needs one time base"
        )
    measured = float(np.median(rates))
    sigma = float(np.median(sigmas))
    if expected is not None and abs(measured / expected.rate - 1) > EXPECT_TOLERANCE:
        raise ClockError(
            f"the vehicles' clocks run at {rate_text(measured)} wall time "
            f"({id_text(list(ids))}, from their {SOURCE}), not at the "
            f"{rate_text(expected.rate)} of {expected.source}"
        )
    nominal = expected.rate if expected is not None else None
    per_vehicle = {int(v): float(r) for v, r in zip(ids, rates, strict=True)}
    return TimeBase(snap(measured, sigma, nominal), measured, sigma, per_vehicle, window)


def timed(rates: ClockRates) -> BoolArray:
    """Vehicles whose estimate rests on :data:`MIN_SPAN` and :data:`MIN_SAMPLES`."""
    return rates.usable(MIN_SPAN, MIN_SAMPLES)


async def measure(stamps: StampLog, rows: Sequence[int], wait: float = MEASURE_WAIT) -> ClockRates:
    """The rates once every row is :func:`timed` to :data:`PRECISION`, or as they are
    when ``wait`` wall seconds have passed (polling the telemetry)."""
    deadline = time.monotonic() + wait
    while True:
        rates = stamps.rates(time.monotonic())
        precise = timed(rates) & (rates.sigma <= PRECISION * rates.rate)
        if precise[list(rows)].all() or time.monotonic() > deadline:
            return rates
        await sleep_after_poll(0.1)


class Follower:
    """The in-flight watch on the vehicles' clock rate; :meth:`check` once a period."""

    def __init__(self, clock: VehicleClock, stamps: StampLog, ids: Sequence[int]) -> None:
        self.clock = clock
        self.stamps = stamps
        self.ids = list(ids)
        self.off = 0  # looks in a row with the fleet's rate off the clock's
        self.disagreeing = False

    def check(self, now: float, rows: BoolArray) -> list[tuple[str, dict[str, Any]]]:
        """Look at the ``rows`` vehicles' rates now; returns the events to log (kind,
        fields), after moving the clock if it has to."""
        rates = self.stamps.rates(now, FOLLOW_WINDOW)
        precise = timed(rates) & (rates.sigma <= FOLLOW_PRECISION * rates.rate)
        seen = np.flatnonzero(rows & precise)
        if not len(seen):
            self.off = 0
            return []
        r, ids = rates.rate[seen], [self.ids[k] for k in seen]
        events = self._agreement(r, ids)
        fleet = float(np.median(r))
        self.off = self.off + 1 if abs(fleet / self.clock.speed - 1) > AGREE_TOLERANCE else 0
        if self.off >= DRIFT_CHECKS:
            self.off = 0
            previous = self.clock.speed
            sigma = float(np.median(rates.sigma[seen]))
            per_vehicle = {v: float(x) for v, x in zip(ids, r, strict=True)}
            window = float(np.median(rates.span[seen]))
            base = TimeBase(snap(fleet, sigma, None), fleet, sigma, per_vehicle, window)
            self.clock.set_speed(base.speed)
            fields = {**base.fields(), "previous": previous, "reason": "drift"}
            events.append(("clock_rate", fields))
        return events

    def _agreement(self, r: FloatArray, ids: list[int]) -> list[tuple[str, dict[str, Any]]]:
        apart = float(r.max()) > float(r.min()) * (1 + AGREE_TOLERANCE)
        was, self.disagreeing = self.disagreeing, apart
        if not apart or was:
            return []
        text = f"the vehicles' clocks disagree: {groups_text(r, ids)}; following their median"
        rates = {str(v): round(float(x), 5) for v, x in zip(ids, r, strict=True)}
        return [("clock_disagree", {"message": text, "rates": rates})]
