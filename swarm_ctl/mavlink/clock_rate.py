"""How fast each vehicle's clock runs against ours, from the stamps it sends.

Every LOCAL_POSITION_NED carries ``time_boot_ms``, the vehicle's own clock: PX4 stamps it
with the estimator sample's ``hrt_absolute_time`` (``mavlink_messages.cpp`` /
``streams/LOCAL_POSITION_NED.hpp``), which in SITL is the simulator's time, scaled by
``PX4_SIM_SPEED_FACTOR`` (SIH sets PX4's clock in lockstep:
``src/modules/simulation/simulator_sih/sih.cpp``); the bundled stub stamps its
simulated time, scaled by ``--speed``. Against our monotonic clock at arrival the stamps
give the vehicle's clock rate: vehicle seconds per wall second.

:class:`StampLog` keeps, per vehicle, a ring of (arrival wall s, vehicle s) samples, at
most one per :data:`GAP` of wall time (the last to arrive in it: of a burst that waited in
the socket, the one that waited least) so that a fast stream does not shorten the window;
only the last :data:`MAX_AGE` wall seconds count. :func:`estimate` times every vehicle at
once. Arrival = stamp / rate + a constant + the latency, and the latency (the link's,
the vehicle's sending, our own reading) is never negative but has a long tail: a stall
of ours or of the link delivers a burst of late samples. So the rate is fitted to the
lower envelope of the samples, as skew is measured between network clocks (Moon, Skelly
and Towsley, "Estimation and removal of clock skew from network delay measurements",
1999): the window is cut into :data:`BINS` bins, each gives the sample that met the
least delay (found with a first guess of the rate, the median slope of pairs half a
window apart, and refined), and the rates from bin j to bin j + BINS/2 are BINS/2
independent estimates, whose spread gives the standard error. Late samples never bend
the line, lost ones only thin the bins, a constant latency drops out, and the jitter
left is that of the best sample of each bin (figures: docs/vehicle-clock.md).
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
BINS = 8  # the window's bins, each giving its least-delayed sample (an even number)
ENVELOPE_ROUNDS = 2  # refinements of the rate that picks the least-delayed samples
STAMP_RESOLUTION = 0.001  # vehicle s: time_boot_ms, truncated (error σ = 1 ms / √12)


@dataclass(frozen=True)
class ClockRates:
    """Per vehicle: ``rate`` (vehicle s per wall s, NaN unknown), its standard error
    ``sigma``, the window's wall ``span`` and the number of ``samples`` in it."""

    rate: FloatArray
    sigma: FloatArray
    span: FloatArray
    samples: IntArray

    def usable(self, min_span: float, min_samples: int) -> BoolArray:
        """Vehicles whose estimate rests on this much window and this many samples."""
        ok = (self.span >= min_span) & (self.samples >= min_samples) & np.isfinite(self.sigma)
        return ok & np.isfinite(self.rate)


class StampLog:
    """The recent (wall, vehicle) time samples of ``n`` vehicles, in rings."""

    def __init__(self, n: int, samples: int = SAMPLES) -> None:
        self.n = n
        self.size = samples
        self.wall = np.zeros((n, samples))
        self.stamp = np.zeros((n, samples))
        # per vehicle, as Python lists: add() runs for every position message received
        self.head = [0] * n  # where the next sample goes
        self.count = [0] * n
        self.slot = [-math.inf] * n  # wall time the newest sample's slot began
        self.last_stamp = [-math.inf] * n

    def add(self, i: int, wall: float, stamp: float) -> None:
        """Vehicle ``i`` stamped ``stamp`` (its s) on a message that arrived at ``wall``."""
        last = self.last_stamp[i]
        if stamp <= last:
            if last - stamp < REBOOT_JUMP:
                return  # a reordered datagram (or a repeat): not news of the clock
            self.count[i] = 0  # the vehicle rebooted: its old samples are another clock
            self.slot[i] = -math.inf
        head = self.head[i]
        if wall - self.slot[i] < GAP:
            k = head - 1 if head else self.size - 1  # same slot: the later sample replaces it
        else:
            k = head
            self.head[i] = head + 1 if head + 1 < self.size else 0
            if self.count[i] < self.size:
                self.count[i] += 1
            self.slot[i] = wall
        self.wall[i, k] = wall
        self.stamp[i, k] = stamp
        self.last_stamp[i] = stamp

    def window(
        self, now: float, max_age: float = MAX_AGE
    ) -> tuple[FloatArray, FloatArray, BoolArray]:
        """(wall, stamp, valid), each (n, samples), oldest first; ``valid`` marks the
        samples of the last ``max_age`` wall seconds (a contiguous run ending the row's
        filled part)."""
        k = np.arange(self.size)
        head, count = np.array(self.head)[:, None], np.array(self.count)[:, None]
        order = (head - count + k) % self.size
        wall = np.take_along_axis(self.wall, order, axis=1)
        stamp = np.take_along_axis(self.stamp, order, axis=1)
        valid = (k < count) & (wall >= now - max_age)
        return wall, stamp, valid

    def rates(self, now: float, max_age: float = MAX_AGE) -> ClockRates:
        """Every vehicle's clock rate over the last ``max_age`` wall seconds."""
        return estimate(*self.window(now, max_age))


def estimate(wall: FloatArray, stamp: FloatArray, valid: BoolArray) -> ClockRates:
    """Clock rates from samples ordered oldest first, ``valid`` a contiguous run per row
    (rows with fewer than two valid samples get NaN)."""
    count = valid.sum(axis=1)
    first = np.argmax(valid, axis=1)
    rate = _pair_median(wall, stamp, count, first)
    sigma = np.full(len(rate), np.nan)
    enough = (count >= 2 * BINS) & (rate > 0)
    if enough.all():  # the usual case: no copies
        rate, sigma = _lower_envelope(wall, stamp, count, first, rate)
    elif enough.any():
        rows = np.flatnonzero(enough)
        rate[rows], sigma[rows] = _lower_envelope(
            wall[rows], stamp[rows], count[rows], first[rows], rate[rows]
        )
    size = wall.shape[1]
    last = np.clip(first + count - 1, 0, size - 1)
    span = np.where(count > 1, _at(wall, last) - _at(wall, first), 0.0)
    return ClockRates(rate, sigma, span, count.astype(np.int64))


def _at(a: FloatArray, index: IntArray) -> FloatArray:
    """a[row, index[row]] for every row."""
    return np.take_along_axis(a, index[:, None], 1)[:, 0]


def _pair_median(
    wall: FloatArray, stamp: FloatArray, count: IntArray, first: IntArray
) -> FloatArray:
    """The first guess: the median slope of split-halves pairs, sample k of the window's
    older half with sample k of its newer half (each sample in one pair)."""
    size = wall.shape[1]
    half = count // 2
    j = np.arange(size // 2)
    in_pair = j[None, :] < half[:, None]
    older = np.where(in_pair, first[:, None] + j, 0)
    newer = np.where(in_pair, older + (count - half)[:, None], 0)
    d_wall = np.take_along_axis(wall, newer, 1) - np.take_along_axis(wall, older, 1)
    d_stamp = np.take_along_axis(stamp, newer, 1) - np.take_along_axis(stamp, older, 1)
    good = in_pair & (d_wall > 0)
    slopes = np.sort(np.where(good, d_stamp / np.where(good, d_wall, 1.0), np.inf), axis=1)
    pairs = good.sum(axis=1)  # the finite slopes come first, sorted
    lo = np.take_along_axis(slopes, np.maximum(pairs - 1, 0)[:, None] // 2, 1)[:, 0]
    hi = np.take_along_axis(slopes, (pairs // 2)[:, None], 1)[:, 0]
    return np.where(pairs > 0, 0.5 * (lo + hi), np.nan)


def _lower_envelope(
    wall: FloatArray, stamp: FloatArray, count: IntArray, first: IntArray, rate: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Rate and standard error through the least-delayed sample of each of BINS bins
    (consecutive runs of the valid samples, ``count`` from ``first``, at least 2 each).

    A sample arrives its latency after it was stamped, and latency is never negative:
    with the rate right, ``wall − stamp / rate`` is a constant plus the latency, and its
    minimum in each bin is the sample that met the least delay. The rates from bin j to
    bin j + BINS/2 are BINS/2 independent estimates: their mean is the rate, their
    standard error its (at least the stamps' truncation's)."""
    n, size = wall.shape
    width = -(-size // BINS)  # the longest a bin can be
    b = np.arange(BINS)
    start = first[:, None] + (b * count[:, None]) // BINS
    end = first[:, None] + ((b + 1) * count[:, None]) // BINS
    index = start[:, :, None] + np.arange(width)
    inside = index < end[:, :, None]
    flat = np.minimum(index, size - 1).reshape(n, -1)
    w = np.take_along_axis(wall, flat, 1).reshape(n, BINS, width)
    s = np.take_along_axis(stamp, flat, 1).reshape(n, BINS, width)
    half = BINS // 2
    for _ in range(ENVELOPE_ROUNDS):
        excess = np.where(inside, w - s / rate[:, None, None], np.inf)
        best = np.argmin(excess, axis=2)[:, :, None]
        bw = np.take_along_axis(w, best, 2)[:, :, 0]
        bs = np.take_along_axis(s, best, 2)[:, :, 0]
        d_stamp = bs[:, half:] - bs[:, :half]
        each = d_stamp / (bw[:, half:] - bw[:, :half])  # BINS/2 independent estimates
        rate = each.mean(axis=1)
    sigma = each.std(axis=1, ddof=1) / math.sqrt(half)
    quantum = STAMP_RESOLUTION / math.sqrt(12) / d_stamp.min(axis=1)
    return rate, np.maximum(sigma, quantum * rate)
