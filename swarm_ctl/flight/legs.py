"""A mission's legs in turn: which target is flown, when it is reached, held and done.

Pure (no I/O, no clocks): ``fly`` and ``simulate`` both step a :class:`Route` once per
control period with what the formation tick computed, so a leg ends the same way in
both: the leader within the leg's reach radius of its target, then the formation
reached (or ``formation_timeout`` after the arrival), then the leg's hold time; then
the next leg starts, or after the last one the mission's end action follows.
Each leg keeps a :class:`LegRecord` (its times, α at reach, formation error) for the
metrics and the flight log.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from swarm_ctl.control import ControlParams, StepResult
from swarm_ctl.control.target import TargetMotion, TargetState
from swarm_ctl.mission import FlightSettings, Mission
from swarm_ctl.record.metrics import RouteTrace

Transition = Literal["reached", "hold", "next", "done"]

#: A mission's default ``flight.formation_timeout``, for runs without a mission file.
FORMATION_TIMEOUT: float = FlightSettings.model_fields["formation_timeout"].default


@dataclass(frozen=True)
class LegPlan:
    """One leg as the controller flies it."""

    index: int
    params: ControlParams
    motion: TargetMotion | None  # None: live (the target's position comes from a link)
    hold_time: float
    keep_leader: bool

    @property
    def moving(self) -> bool:
        """Whether the target may move (a live one may)."""
        return self.motion is None or self.motion.moving


def plans(mission: Mission) -> tuple[LegPlan, ...]:
    """Every leg of ``mission`` (a single ``target`` is one)."""
    hold = mission.flight.hold_time
    return tuple(
        LegPlan(
            index=k,
            params=mission.leg_params(k),
            motion=leg.motion,
            hold_time=hold if leg.hold_time is None else leg.hold_time,
            keep_leader=leg.keep_leader,
        )
        for k, leg in enumerate(mission.route)
    )


def _rounded(value: float | None, digits: int = 3) -> float | None:
    return None if value is None or not math.isfinite(value) else round(value, digits)


@dataclass
class LegRecord:
    """What happened on one leg (times are the controller's, seconds)."""

    leg: int
    t_start: float
    t_reached: float | None = None  # the leader first within r^τ of the target
    alpha_at_reach: float | None = None  # rad, α at that tick
    t_formed: float | None = None  # the core's FormationReached on this leg
    t_hold: float | None = None
    formed_at_hold: bool = False
    t_end: float | None = None
    max_error_held: float = 0.0  # m, formation error during the hold
    max_target_distance_held: float = 0.0  # m, leader to target during the hold
    final_error: float = math.inf

    def fields(self) -> dict[str, Any]:
        """Plain JSON: times from the leg's start, α in degrees."""

        def since(t: float | None) -> float | None:
            return _rounded(None if t is None else t - self.t_start)

        alpha = None if self.alpha_at_reach is None else math.degrees(self.alpha_at_reach)
        return {
            "leg": self.leg,
            "t_start": _rounded(self.t_start),
            "time_to_target": since(self.t_reached),
            "time_to_formation": since(self.t_formed),
            "alpha_at_reach_deg": _rounded(alpha, 4),
            "time_to_hold": since(self.t_hold),
            "formed_at_hold": self.formed_at_hold,
            "duration": since(self.t_end),
            "max_formation_error_held": _rounded(self.max_error_held, 4)
            if self.t_hold is not None
            else None,
            "max_leader_distance_held": _rounded(self.max_target_distance_held, 4)
            if self.t_hold is not None
            else None,
            "final_formation_error": _rounded(self.final_error, 4),
        }


@dataclass
class Route:
    """The legs in turn, stepped once per control period by :meth:`update`."""

    legs: tuple[LegPlan, ...]
    formation_timeout: float
    t0: float = 0.0
    index: int = 0
    state: Literal["approach", "hold", "done"] = "approach"
    records: list[LegRecord] = field(default_factory=list)
    _hold_until: float = math.inf

    def __post_init__(self) -> None:
        if not self.legs:
            raise ValueError("a route needs at least one leg")
        self.records = [LegRecord(0, self.t0)]

    @property
    def leg(self) -> LegPlan:
        return self.legs[self.index]

    @property
    def record(self) -> LegRecord:
        return self.records[-1]

    @property
    def last(self) -> bool:
        return self.index == len(self.legs) - 1

    def target(self, t: float, live: TargetState | None = None) -> TargetState | None:
        """The target now for the law: None for a fixed one (the law's own
        ``params.target``), the motion's state, or the ``live`` state of a followed one."""
        motion = self.leg.motion
        if motion is None:
            return live
        if not motion.moving:
            return None
        return motion.state(t - self.record.t_start)

    def target_position(self, t: float, live: TargetState | None = None) -> tuple[float, float]:
        """Where the target is now (the fixed one's position when it does not move)."""
        state = self.target(t, live)
        if state is None:
            return self.leg.params.target
        return (float(state.position[0]), float(state.position[1]))

    def update(
        self,
        t: float,
        law: StepResult,
        leader_pos: np.ndarray | None,
        formed: bool,
        live: TargetState | None = None,
    ) -> Transition | None:
        """Advance on this period's law step: ``leader_pos`` is the leader's measured
        position (None: no leader), ``formed`` the core's formation state."""
        if self.state == "done":
            return None
        rec = self.record
        if self.state == "hold":
            rec.max_error_held = max(rec.max_error_held, law.formation_error)
            if leader_pos is not None:
                aim = np.asarray(self.target_position(t, live))
                dist = float(np.hypot(*(leader_pos - aim)))
                rec.max_target_distance_held = max(rec.max_target_distance_held, dist)
        rec.final_error = law.formation_error
        if formed and rec.t_formed is None:
            rec.t_formed = t
        if self.state == "hold":
            return self._after_hold(t) if t >= self._hold_until else None
        return self._approach(t, law, leader_pos, formed, live)

    def _approach(
        self,
        t: float,
        law: StepResult,
        leader_pos: np.ndarray | None,
        formed: bool,
        live: TargetState | None,
    ) -> Transition | None:
        rec = self.record
        if rec.t_reached is None:
            if leader_pos is None:
                return None
            aim = np.asarray(self.target_position(t, live))
            if float(np.hypot(*(leader_pos - aim))) > self.leg.params.reach_radius:
                return None
            rec.t_reached, rec.alpha_at_reach = t, law.alpha
            return "reached"
        if formed or t - rec.t_reached > self.formation_timeout:
            self.state = "hold"
            rec.t_hold, rec.formed_at_hold = t, formed
            self._hold_until = t + self.leg.hold_time
            return "hold"
        return None

    def _after_hold(self, t: float) -> Transition:
        self.record.t_end = t
        if self.last:
            self.state = "done"
            return "done"
        self.index += 1
        self.state = "approach"
        self._hold_until = math.inf
        self.records.append(LegRecord(self.index, t))
        return "next"

    def pause(self, dt: float) -> None:
        """``dt`` seconds in which the leg did not fly (its followed target was lost):
        a hold under way lasts that much longer."""
        if self.state == "hold":
            self._hold_until += dt

    def start(self, t: float) -> None:
        """The first leg begins at ``t`` (the formation phase's first tick)."""
        self.t0 = t
        self.records[0].t_start = t

    def summary(self) -> list[dict[str, Any]]:
        """Every leg begun so far, as :meth:`LegRecord.fields`."""
        return [r.fields() for r in self.records]


def route_trace(
    legs: tuple[LegPlan, ...],
    starts: list[float],
    t: np.ndarray,
    followed: list[tuple[float, float, float]] | None = None,
) -> RouteTrace | None:
    """Each sample's leg and target from the times the legs began (a flight's log):
    None for one fixed target, which the metrics judge as the paper's figures are.
    A followed target's samples come from ``followed`` ((t, x, y) as the flight saw
    it, its ``target`` events), interpolated."""
    if len(legs) == 1 and not legs[0].moving:
        return None
    begun = np.asarray(starts or [0.0], dtype=np.float64)
    leg = np.clip(np.searchsorted(begun, t, side="right") - 1, 0, len(begun) - 1)
    live = np.asarray(followed or [(0.0, math.nan, math.nan)], dtype=np.float64)
    target = np.empty((t.size, 2))
    for k, (when, row) in enumerate(zip(t, leg, strict=True)):
        plan = legs[int(row)]
        motion = plan.motion
        if motion is None:
            target[k] = [np.interp(when, live[:, 0], live[:, c]) for c in (1, 2)]
        else:
            target[k] = motion.state(float(when - begun[row])).position
    return RouteTrace(leg.astype(np.int64), target, tuple(p.params for p in legs))
