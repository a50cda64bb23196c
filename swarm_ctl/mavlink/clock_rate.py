"""How fast each vehicle's clock runs against ours, from the stamps it sends.

Every LOCAL_POSITION_NED carries ``time_boot_ms``, the vehicle's own clock: PX4 stamps it
with the estimator sample's ``hrt_absolute_time`` (``mavlink_messages.cpp`` /
``streams/LOCAL_POSITION_NED.hpp``), which in SITL is the simulator's time, scaled by
``PX4_SIM_SPEED_FACTOR`` (SIH sets PX4's clock in lockstep:
``src/modules/simulation/simulator_sih/sih.cpp``); the bundled stub stamps its
simulated time, scaled by ``--speed``. Against our monotonic clock at arrival the stamps
give the vehicle's clock rate: vehicle seconds per wall second.

:class:`StampLog` keeps, per vehicle, a ring of (arrival wall s, vehicle s) samples, at
most one per :data:`GAP` of wall time so a fast stream does not shorten the window, and
only the last :data:`MAX_AGE` wall seconds count. :func:`estimate` fits the rate of
every vehicle at once: the median of split-halves slopes, sample k of the window's older
half paired with sample k of its newer half. That is Theil–Sen restricted to pairs half a
window apart, where the arrival jitter matters least (jitter δ moves a slope by about
δ / (span / 2)); each sample is in one pair, so the pairs are independent. It is robust
where a least-squares line is not: a stall of ours or of the link delivers a burst of
late samples, which spoils a few pairs and not the median; lost packets only thin the
window; a constant latency drops out of every slope.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

FloatArray = np.ndarray[Any, np.dtype[np.float64]]
IntArray = np.ndarray[Any, np.dtype[np.int64]]
BoolArray = np.ndarray[Any, np.dtype[np.bool_]]

SAMPLES = 128  # per vehicle: 3.2 s of window at one sample per GAP
GAP = 0.025  # wall s: at most one sample per vehicle this often
MAX_AGE = 4.0  # wall s: older samples no longer count
REBOOT_JUMP = 1.0  # vehicle s: a stamp this far back is a reboot (or the 49-day wrap)
_MAD_TO_SIGMA = 1.4826  # of a normal distribution
_MEDIAN_EFFICIENCY = 1.2533  # standard error of a median / of a mean, normal samples


@dataclass(frozen=True)
class ClockRates:
    """Per vehicle: ``rate`` (vehicle s per wall s, NaN unknown), its standard error
    ``sigma``, the window's wall ``span`` and the number of ``pairs`` behind it."""

    rate: FloatArray
    sigma: FloatArray
    span: FloatArray
    pairs: IntArray

    def usable(self, min_span: float, min_pairs: int) -> BoolArray:
        """Vehicles whose estimate rests on at least this much window and this many pairs."""
        return (self.span >= min_span) & (self.pairs >= min_pairs) & np.isfinite(self.rate)


class StampLog:
    """The recent (wall, vehicle) time samples of ``n`` vehicles, in rings."""

    def __init__(self, n: int, samples: int = SAMPLES) -> None:
        self.n = n
        self.size = samples
        self.wall = np.zeros((n, samples))
        self.stamp = np.zeros((n, samples))
        self.head = np.zeros(n, np.int64)  # where the next sample goes
        self.count = np.zeros(n, np.int64)
        self.last_wall = np.full(n, -math.inf)
        self.last_stamp = np.full(n, -math.inf)

    def add(self, i: int, wall: float, stamp: float) -> None:
        """Vehicle ``i`` stamped ``stamp`` (its s) on a message that arrived at ``wall``."""
        last = self.last_stamp[i]
        if stamp < last:
            if last - stamp < REBOOT_JUMP:
                return  # a reordered datagram: older than what we have, not a new clock
            self.count[i] = 0  # the vehicle rebooted: its old samples are another clock
        elif wall - self.last_wall[i] < GAP:
            return
        k = self.head[i]
        self.wall[i, k] = wall
        self.stamp[i, k] = stamp
        self.head[i] = (k + 1) % self.size
        self.count[i] = min(self.count[i] + 1, self.size)
        self.last_wall[i] = wall
        self.last_stamp[i] = stamp

    def window(
        self, now: float, max_age: float = MAX_AGE
    ) -> tuple[FloatArray, FloatArray, BoolArray]:
        """(wall, stamp, valid), each (n, samples), oldest first; ``valid`` marks the
        samples of the last ``max_age`` wall seconds (a contiguous run ending the row's
        filled part)."""
        k = np.arange(self.size)
        order = (self.head[:, None] - self.count[:, None] + k) % self.size
        wall = np.take_along_axis(self.wall, order, axis=1)
        stamp = np.take_along_axis(self.stamp, order, axis=1)
        valid = (k < self.count[:, None]) & (wall >= now - max_age)
        return wall, stamp, valid

    def rates(self, now: float, max_age: float = MAX_AGE) -> ClockRates:
        """Every vehicle's clock rate over the last ``max_age`` wall seconds."""
        return estimate(*self.window(now, max_age))


def estimate(wall: FloatArray, stamp: FloatArray, valid: BoolArray) -> ClockRates:
    """Clock rates from samples ordered oldest first, ``valid`` a contiguous run per row.

    Rows with fewer than two valid samples get NaN (and 0 pairs)."""
    n, size = wall.shape
    count = valid.sum(axis=1)
    first = np.argmax(valid, axis=1)
    half = count // 2
    j = np.arange(size // 2)
    in_pair = j[None, :] < half[:, None]
    older = np.where(in_pair, first[:, None] + j, 0)
    newer = np.where(in_pair, older + (count - half)[:, None], 0)
    d_wall = np.take_along_axis(wall, newer, 1) - np.take_along_axis(wall, older, 1)
    d_stamp = np.take_along_axis(stamp, newer, 1) - np.take_along_axis(stamp, older, 1)
    good = in_pair & (d_wall > 0)
    slopes = np.where(good, d_stamp / np.where(good, d_wall, 1.0), np.nan)
    pairs = good.sum(axis=1)
    rate = np.full(n, np.nan)
    sigma = np.full(n, np.nan)
    rows = np.flatnonzero(pairs > 0)
    if len(rows):
        s = slopes[rows]
        rate[rows] = np.nanmedian(s, axis=1)
        mad = np.nanmedian(np.abs(s - rate[rows, None]), axis=1)
        sigma[rows] = _MEDIAN_EFFICIENCY * _MAD_TO_SIGMA * mad / np.sqrt(pairs[rows])
    last = np.clip(first + count - 1, 0, size - 1)
    span = np.where(
        count > 1,
        np.take_along_axis(wall, last[:, None], 1)[:, 0]
        - np.take_along_axis(wall, first[:, None], 1)[:, 0],
        0.0,
    )
    return ClockRates(rate, sigma, span, pairs.astype(np.int64))
