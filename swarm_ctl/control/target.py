"""The target over time: where it is and how fast it moves at a given time (pure).

The paper's target is a fixed point; a target may also move (docs/control-law.md,
"A moving target"). The control step takes the target's :class:`TargetState` each tick
as an input, like the vehicles' positions; a :class:`TargetMotion` says what that state
is at a time measured from the start of the leg. The stationary target is the special
case of velocity zero, and the core is then bit for bit the paper's law.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import numpy as np

from swarm_ctl.control.params import FloatArray


class TargetState(NamedTuple):
    """The target at one instant: position p_t [m] and velocity v_t [m/s], each (2,)."""

    position: FloatArray
    velocity: FloatArray


def target_state(
    position: tuple[float, float], velocity: tuple[float, float] = (0.0, 0.0)
) -> TargetState:
    """A :class:`TargetState` from two pairs (a fresh float64 array each)."""
    return TargetState(np.array(position, dtype=np.float64), np.array(velocity, dtype=np.float64))


class TargetMotion(Protocol):
    """Where a target is ``t`` seconds after its leg started."""

    @property
    def moving(self) -> bool:
        """False for a target that never moves (the paper's case)."""

    def state(self, t: float) -> TargetState:
        """The target at leg time ``t`` [s]."""


@dataclass(frozen=True)
class Constant:
    """A target starting at ``start`` and moving at constant ``velocity`` (zero: fixed)."""

    start: tuple[float, float]
    velocity: tuple[float, float] = (0.0, 0.0)

    @property
    def moving(self) -> bool:
        return self.velocity != (0.0, 0.0)

    def state(self, t: float) -> TargetState:
        v = np.array(self.velocity, dtype=np.float64)
        return TargetState(np.array(self.start, dtype=np.float64) + max(t, 0.0) * v, v)


@dataclass(frozen=True)
class Track:
    """Waypoints with times, flown piecewise linearly: before the first time the target
    waits at the first point, after the last it stays at the last (velocity zero).

    ``times`` (K,) strictly increasing [s, from the leg's start], ``points`` (K, 2).
    """

    times: tuple[float, ...]
    points: tuple[tuple[float, float], ...]
    _t: FloatArray = field(init=False, repr=False, compare=False)
    _p: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        t = np.asarray(self.times, dtype=np.float64)
        p = np.asarray(self.points, dtype=np.float64).reshape(-1, 2)
        if t.size < 1 or t.size != p.shape[0]:
            raise ValueError("a track needs as many times as points, at least one")
        if np.any(np.diff(t) <= 0.0):
            raise ValueError("track times must increase")
        object.__setattr__(self, "_t", t)
        object.__setattr__(self, "_p", p)

    @property
    def moving(self) -> bool:
        return bool(self._p.shape[0] > 1 and np.any(self._p[1:] != self._p[:-1]))

    def state(self, t: float) -> TargetState:
        times, pts = self._t, self._p
        if t <= times[0] or times.size == 1:
            return TargetState(pts[0].copy(), np.zeros(2))
        if t >= times[-1]:
            return TargetState(pts[-1].copy(), np.zeros(2))
        k = int(np.searchsorted(times, t, side="right")) - 1
        velocity = (pts[k + 1] - pts[k]) / (times[k + 1] - times[k])
        return TargetState(pts[k] + (t - times[k]) * velocity, velocity)

    def speeds(self) -> FloatArray:
        """Each segment's speed [m/s] (K−1,)."""
        return np.asarray(
            np.hypot(*(np.diff(self._p, axis=0) / np.diff(self._t)[:, None]).T), dtype=np.float64
        )
