"""Where each vehicle will be when a setpoint computed now reaches it (pure, no I/O).

A vehicle's velocity loop follows the setpoint with a first-order lag τ, and the link
delays both ways: its position sample is ``age`` old when we read it and left the
vehicle half a round trip before that; our setpoint lands half a round trip after we
send it. For the lag, p + τ·v is exactly the position of the ideal double integrator the
law was designed for; for the delay, that position moves on by the setpoints we sent
meanwhile, which we know (a Smith predictor). docs/control-law.md, "Acting on where the
vehicles are going", derives both.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from swarm_ctl.control.target import TargetState

FloatArray = NDArray[np.float64]

#: Delays longer than this [s] are cut to it (a vehicle silent for that long has left
#: the formation anyway, flight.link_timeout).
MAX_DELAY = 3.0


class Predictor:
    """The setpoints sent over the last :data:`MAX_DELAY` seconds, and the prediction.

    The record is a ring of running sums of the setpoints sent (one row per period), so
    a tick costs O(N) whatever the delays: the setpoints sent over the last m periods are
    the difference of two rows, not a sum over the history.
    """

    def __init__(self, tau: float, dt: float) -> None:
        self.tau = tau
        self.dt = dt
        self._slots = math.ceil(MAX_DELAY / dt) + 1
        self._sums: FloatArray | None = None  # (slots + 1, N, 2) running sums, a ring
        self._head = 0  # the row of the newest sum
        self._count = 0  # periods recorded (at most slots)

    def record(self, v_sent: FloatArray) -> None:
        """The setpoints streamed during the period that ends now."""
        v = np.nan_to_num(np.asarray(v_sent, dtype=np.float64))
        if self._sums is None or self._sums.shape[1:] != v.shape:
            self._sums = np.zeros((self._slots + 1, *v.shape))
            self._head = self._count = 0
        newest = self._sums[self._head] + v
        self._head = (self._head + 1) % len(self._sums)
        self._sums[self._head] = newest
        self._count = min(self._count + 1, self._slots)

    def predict(
        self, pos: FloatArray, vel: FloatArray | None, delay: FloatArray | None = None
    ) -> FloatArray:
        """p + τ·v, moved on by the setpoints sent during each vehicle's ``delay`` [s]
        (sample age plus round trip); without a record of them, at the velocity v."""
        if vel is None:
            return pos
        v = np.nan_to_num(vel)
        ahead = pos + self.tau * v if self.tau else pos
        if delay is None:
            return ahead
        d = np.clip(np.nan_to_num(np.asarray(delay, dtype=np.float64)), 0.0, MAX_DELAY)
        if self._sums is None or self._count == 0:
            return ahead + d[:, None] * v
        return ahead + self._travel(d, v)

    def predict_target(self, target: TargetState | None) -> TargetState | None:
        """The target where it will be as far ahead as the vehicles are seen, p_t + τ·v_t
        (None: the fixed target, which goes nowhere)."""
        if target is None or not self.tau:
            return target
        return TargetState(target.position + self.tau * target.velocity, target.velocity)

    def _travel(self, delay: FloatArray, v: FloatArray) -> FloatArray:
        """∫ v_sent over the last ``delay`` seconds per vehicle (periods beyond the record
        at the oldest recorded setpoint)."""
        assert self._sums is not None
        sums, size = self._sums, len(self._sums)
        periods = delay / self.dt
        whole = np.minimum(np.floor(periods).astype(np.int64), self._count)
        part = periods - whole  # beyond the record too, when whole == count
        rows = np.arange(v.shape[0])
        newest = sums[self._head]
        recent = newest - sums[(self._head - whole) % size, rows]  # the last `whole` periods
        j = np.minimum(whole, self._count - 1)  # the period before them (newest first)
        nxt = sums[(self._head - j) % size, rows] - sums[(self._head - j - 1) % size, rows]
        return (recent + part[:, None] * nxt) * self.dt


#: How long PX4 keeps flying its last setpoint after the offboard stream stops before it
#: fails over (COM_OF_LOSS_T's default, s); the stub does the same.
OFFBOARD_LOSS_TIME = 1.0


def stop_point(pos: FloatArray, vel: FloatArray, decel: float) -> FloatArray:
    """Where a vehicle we no longer hear from ends up: it flies on at its last velocity
    until its offboard-loss failsafe (:data:`OFFBOARD_LOSS_TIME`), then brakes at
    ``decel`` to a hover (PX4's hold or loiter), v·T + v·‖v‖/(2a) beyond its last report.
    The law keeps it there as an obstacle, not where it was last heard."""
    v = np.nan_to_num(vel)
    speed = np.hypot(v[:, 0], v[:, 1])[:, None]
    return pos + v * (OFFBOARD_LOSS_TIME + speed / (2.0 * decel))
