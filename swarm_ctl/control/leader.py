"""Leader election and re-election (Remark 2), and the trap detector.

The robot closest to the target leads until it is broken or trapped; the detector
samples the leader's progress toward the target into a ring buffer, off the hot path
(docs/control-law.md, "The leader and the trap detector").
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from swarm_ctl.control.params import ControlParams, FloatArray
from swarm_ctl.control.plane import ComplexArray, point

BoolArray = NDArray[np.bool_]

TRAP_SLOTS = 64
SAMPLES_PER_WINDOW = 32


@dataclass(frozen=True)
class LeaderChanged:
    """The lead passed from ``old`` to ``new`` (row indices; old = −1 at start).

    reason: ``"initial"``, ``"broken"``, ``"trapped"`` or ``"leg"`` (a new leg's
    target is closer to another robot, see :func:`hand_over`).
    """

    t: float
    old: int
    new: int
    reason: str


@dataclass(frozen=True)
class LeaderMemory:
    """Who leads, since when, and the trap detector's ring buffer (never mutated)."""

    leader: int = -1
    since: float = 0.0
    next_sample: float = 0.0
    head: int = 0
    hist_t: FloatArray = field(default_factory=lambda: np.full(TRAP_SLOTS, -np.inf))
    hist_d: FloatArray = field(default_factory=lambda: np.full(TRAP_SLOTS, np.inf))


def elect(
    z: ComplexArray, active: BoolArray, target: tuple[float, float], exclude: int = -1
) -> int:
    """Index of the active robot closest to the target, skipping ``exclude`` if any
    other robot is active; −1 if no robot is active."""
    d2 = np.abs(z - point(target))
    cand = active.copy()
    if 0 <= exclude < cand.shape[0] and cand.sum() > 1:
        cand[exclude] = False
    if not cand.any():
        return -1
    return int(np.argmin(np.where(cand, d2, np.inf)))


def _take_office(leader: int, t: float) -> LeaderMemory:
    return LeaderMemory(leader=leader, since=t, next_sample=t)


def trapped(memory: LeaderMemory, t: float, dist: float, params: ControlParams) -> bool:
    """Whether the leader is trapped: farther than ``trap_min_factor``·r^τ from the
    target, and less than ``trap_progress`` closer to it than at the latest sample of its
    tenure that is at least ``trap_window`` old."""
    if dist <= params.trap_min_factor * params.reach_radius:
        return False
    old = (memory.hist_t <= t - params.trap_window) & (memory.hist_t >= memory.since)
    if not old.any():
        return False
    ref = int(np.argmax(np.where(old, memory.hist_t, -np.inf)))
    return bool(memory.hist_d[ref] - dist < params.trap_progress)


def record(memory: LeaderMemory, t: float, dist: float, params: ControlParams) -> LeaderMemory:
    """Store one (t, distance) sample in a copy of the ring buffer."""
    hist_t, hist_d = memory.hist_t.copy(), memory.hist_d.copy()
    hist_t[memory.head] = t
    hist_d[memory.head] = dist
    period = params.trap_window / SAMPLES_PER_WINDOW
    return replace(
        memory,
        hist_t=hist_t,
        hist_d=hist_d,
        head=(memory.head + 1) % TRAP_SLOTS,
        next_sample=max(memory.next_sample + period, t + 0.5 * period),
    )


def update_leader(
    memory: LeaderMemory,
    z: ComplexArray,
    active: BoolArray,
    t: float,
    params: ControlParams,
    target: tuple[float, float] | None = None,
) -> tuple[LeaderMemory, tuple[LeaderChanged, ...]]:
    """Elect, keep or replace the leader; returns the new memory and any event.

    ``target``: where the target is now (None: ``params.target``, the fixed one)."""
    aim = params.target if target is None else target
    old = memory.leader
    if old < 0 or old >= z.shape[0] or not active[old]:
        new = elect(z, active, aim)
        if new < 0:
            return LeaderMemory(), ()
        reason = "initial" if old < 0 else "broken"
        return _take_office(new, t), (LeaderChanged(t, old, new, reason),)
    if t < memory.next_sample:
        return memory, ()
    dist = abs(complex(z[old]) - point(aim))
    if trapped(memory, t, dist, params):
        new = elect(z, active, aim, exclude=old)
        if new != old:
            return _take_office(new, t), (LeaderChanged(t, old, new, "trapped"),)
    return record(memory, t, dist, params), ()


def hand_over(
    memory: LeaderMemory,
    z: ComplexArray,
    active: BoolArray,
    t: float,
    target: tuple[float, float],
    keep: bool,
) -> tuple[LeaderMemory, tuple[LeaderChanged, ...]]:
    """The leader for a new leg toward ``target``: the paper's rule again (the active
    robot closest to the target), or the current leader if ``keep`` and it is active.
    Either way its tenure starts now: progress toward the old target says nothing
    about a trap on the way to the new one."""
    old = memory.leader
    alive = 0 <= old < z.shape[0] and bool(active[old])
    new = old if keep and alive else elect(z, active, target)
    if new < 0:
        return LeaderMemory(), ()
    events = () if new == old else (LeaderChanged(t, old, new, "leg"),)
    return _take_office(new, t), events
