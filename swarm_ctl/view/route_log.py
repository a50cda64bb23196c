"""Which leg a logged flight flew and where its target was, at any log time (replay).

A flight log does not sample the target: it writes a ``phase`` event with a ``leg``
field when each leg begins (``formation``), and for a followed target a ``target``
event (x, y, leg) with each trajectory sample. With the mission's route that is
enough: a leg's target at log time ``t`` is its motion (velocity or track) at ``t``
minus the leg's start, or the followed target's reports interpolated, as the flight
itself drew them (the same rule as the metrics' ``route_trace``).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from typing import Protocol

import numpy as np

from swarm_ctl.control.target import TargetMotion, TargetState, target_state
from swarm_ctl.mission import Mission

#: The phase a leg begins with; its event carries the leg's index.
LEG_PHASE = "formation"


class Logged(Protocol):
    """An event of the log (:class:`~swarm_ctl.view.replay_log.LogEvent`)."""

    @property
    def t(self) -> float: ...
    @property
    def kind(self) -> str: ...
    @property
    def fields(self) -> dict[str, object]: ...


def _number(value: object) -> float:
    return float(value) if isinstance(value, int | float) else math.nan


class RouteLog:
    """The mission's legs placed on the log's time line."""

    def __init__(self, mission: Mission, events: Sequence[Logged]) -> None:
        self.motions: tuple[TargetMotion | None, ...] = tuple(leg.motion for leg in mission.route)
        self.count = len(self.motions)
        begun: dict[int, float] = {}
        for e in events:
            if e.kind == "phase" and e.fields.get("phase") == LEG_PHASE:
                leg = e.fields.get("leg", 0)  # a log older than legs: its one leg
                if isinstance(leg, int) and 0 <= leg < self.count and leg not in begun:
                    begun[leg] = e.t
        ordered = sorted(begun.items())
        self.legs = [k for k, _ in ordered] or [0]
        self.starts = [t for _, t in ordered] or [math.inf]
        self.followed: dict[int, np.ndarray] = {}
        for k in range(self.count):
            rows = [
                (e.t, _number(e.fields.get("x")), _number(e.fields.get("y")))
                for e in events
                if e.kind == "target" and e.fields.get("leg", 0) == k
            ]
            rows = [r for r in rows if math.isfinite(r[1]) and math.isfinite(r[2])]
            if rows:
                self.followed[k] = np.asarray(rows, dtype=np.float64)

    def leg_at(self, t: float) -> int:
        """The leg flown at log time ``t`` (the first before the formation began)."""
        k = bisect.bisect_right(self.starts, t) - 1
        return self.legs[max(k, 0)]

    def start_of(self, leg: int) -> float:
        """When ``leg`` began (inf: not in this log)."""
        return self.starts[self.legs.index(leg)] if leg in self.legs else math.inf

    def target_at(self, t: float) -> TargetState | None:
        """The flown leg's target at ``t``; None for a followed one never reported."""
        leg = self.leg_at(t)
        motion = self.motions[leg]
        if motion is not None:
            since = t - self.start_of(leg)
            return motion.state(since if math.isfinite(since) else 0.0)
        live = self.followed.get(leg)
        if live is None:
            return None
        times, x, y = live[:, 0], live[:, 1], live[:, 2]
        position = (float(np.interp(t, times, x)), float(np.interp(t, times, y)))
        k = int(np.searchsorted(times, t, side="right"))
        if 0 < k < times.size:  # between two reports: the segment's velocity
            dt = times[k] - times[k - 1]
            velocity = ((x[k] - x[k - 1]) / dt, (y[k] - y[k - 1]) / dt) if dt > 0 else (0.0, 0.0)
            return target_state(position, (float(velocity[0]), float(velocity[1])))
        return target_state(position)

    def law_target(self, t: float) -> TargetState | None:
        """What the flight's law was given at ``t`` (:meth:`Route.target`'s rule): None
        for a fixed target (the law's own ``params.target``)."""
        motion = self.motions[self.leg_at(t)]
        if motion is not None and not motion.moving:
            return None
        return self.target_at(t)
