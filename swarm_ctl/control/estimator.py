"""The controller's own estimate of every vehicle: what the law and the envelope act on.

A vehicle reports its EKF's estimate, and that estimate is wrong in two ways
(docs/simulation.md, "Noise and wind"):

- slowly: GNSS-aided position error is correlated over seconds (a Gauss-Markov
  process with a time constant of several seconds). No filter at the control rate can
  tell it from motion without lagging the vehicle by as much, so the estimate passes
  the reported position and velocity through; the formation tolerates such noise by
  construction (active circles of d/2, a separation floor of several σ) and the line's
  heading near the target comes from the approach line, not from the leader's noisy
  bearing (:func:`swarm_ctl.control.geometry.formation_heading`). The velocity enters
  the law only through the look-ahead p + τ·v, where 0.1 m/s of noise is 2.5 cm.
- suddenly: an estimator reset (PX4 counts them in ``vehicle_local_position``'s
  ``xy_reset_counter``; LOCAL_POSITION_NED carries no counter) moves the reported
  position by metres in one sample. Passed on, the law would see a vehicle teleport and
  command a metres-per-second correction at once. A fresh sample (timed by the vehicle's
  own clock, so a bunch of late datagrams is no jump) further from where the
  previous one and its velocity put the vehicle than it could have flown in between
  (:data:`RESET_GATE` plus half the acceleration limit times the gap squared) is a
  reset: the estimate re-anchors on the new position, and the jump is carried as an
  offset that fades over :data:`REANCHOR_TIME`, so the law sees the vehicle glide to its
  new place instead of being yanked there. The velocity is not touched by a jump.

Vectorised over vehicles: one call per control period for the whole swarm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from swarm_ctl.control.params import FloatArray

BoolArray = NDArray[np.bool_]

#: m a fresh sample may miss the prediction by before it counts as a reset: several σ of
#: a GNSS-aided estimate's sample-to-sample change, well below a reset's metres
RESET_GATE = 1.0
#: s over which a reset's jump fades into the estimate the law sees (e-folding time)
REANCHOR_TIME = 2.0
OFFSET_GONE = 1e-6  # m: a faded offset below this is dropped (the reports pass through)


@dataclass
class VehicleEstimate:
    """Per-vehicle memory of the last fresh sample and the fading reset offset."""

    max_accel: float  # m/s², how fast a vehicle can change its velocity (the mission's)
    pos: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))  # last fresh sample
    vel: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    stamp: FloatArray = field(default_factory=lambda: np.zeros(0))  # its time
    offset: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))  # fading jump
    resets: FloatArray = field(default_factory=lambda: np.zeros(0))  # detected per vehicle
    t: float = math.nan  # the last update

    def update(
        self, t: float, pos: FloatArray, vel: FloatArray, stamp: FloatArray | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """The estimate at ``t`` from the reported (N,2) ``pos``/``vel``; ``stamp`` (N,)
        is when each row was sampled, on any clock of seconds per row (the vehicle's own
        ``time_boot_ms`` in flight; NaN: never; None: every row is fresh at ``t``)."""
        n = pos.shape[0]
        now = np.full(n, t) if stamp is None else np.asarray(stamp, dtype=np.float64)
        if self.pos.shape[0] != n:
            self._start(t, pos, vel, now)
            return pos, vel
        self.offset *= math.exp(-max(t - self.t, 0.0) / REANCHOR_TIME)
        self.offset[np.abs(self.offset) < OFFSET_GONE] = 0.0
        self.t = t
        had = np.isfinite(self.stamp) & np.isfinite(self.pos).all(axis=1)
        fresh = np.isfinite(now) & np.isfinite(pos).all(axis=1) & (~had | (now != self.stamp))
        if fresh.any():
            self._take(pos, vel, now, fresh, fresh & had & (now > self.stamp))
        if not self.offset.any():
            return pos, vel
        return pos + self.offset, vel

    def _start(self, t: float, pos: FloatArray, vel: FloatArray, now: FloatArray) -> None:
        n = pos.shape[0]
        self.pos, self.vel, self.stamp = pos.copy(), np.nan_to_num(vel).copy(), now.copy()
        self.offset, self.resets, self.t = np.zeros((n, 2)), np.zeros(n), t

    def _take(
        self, pos: FloatArray, vel: FloatArray, now: FloatArray, fresh: BoolArray, check: BoolArray
    ) -> None:
        """Fold the fresh rows in; a ``check`` row (one with an earlier sample to predict
        from; not the first, nor one whose clock went back, a reboot) that misses its
        prediction by more than it could have flown is a reset: its jump goes into the
        fading offset."""
        gap = np.where(check, now - self.stamp, 0.0)
        miss = np.nan_to_num(pos - (self.pos + self.vel * gap[:, None]))
        bound = RESET_GATE + 0.5 * self.max_accel * gap * gap
        jump = check & (np.hypot(miss[:, 0], miss[:, 1]) > bound)
        if jump.any():
            self.offset[jump] -= miss[jump]
            self.resets += jump
        self.pos[fresh] = pos[fresh]
        self.vel[fresh] = np.nan_to_num(vel[fresh])
        self.stamp[fresh] = now[fresh]
