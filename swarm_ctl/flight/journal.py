"""What the flight tells its log, its result and the operator, in one place.

The sequence decides; the journal writes it down: every phase change, refusal, drop,
leader change, formation event and envelope intervention goes to ``events.jsonl``,
into the :class:`FlightResult` where it matters for the outcome, and into the one
line the live view shows.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Protocol

from swarm_ctl.clock import VehicleClock
from swarm_ctl.control import Event, FormationLost, FormationReached, LeaderChanged
from swarm_ctl.flight.check import CheckReport
from swarm_ctl.mavlink.fleet import FloatArray
from swarm_ctl.safety import supervisor
from swarm_ctl.view.viewer import Viewer


class Phase(StrEnum):
    CONNECT = "connect"
    ARM = "arm"
    CLIMB = "climb"
    FORMATION = "formation"
    HOLD = "hold"
    LAND = "land"
    DONE = "done"
    ABORT = "abort"


@dataclass
class FlightResult:
    """What the flight recorded of how it ended; :mod:`swarm_ctl.flight.outcome` judges it.

    ``ok`` says the sequence ran to its end (phase ``done``), not that the flight
    succeeded: a completed flight may still have lost a vehicle or never formed.
    """

    ok: bool
    phase: Phase
    reason: str = ""
    arrived: bool = False
    formation_reached_at: float | None = None
    #: the core held the formation at the target (in the hold before landing)
    formed: bool = False
    #: mission ids of the vehicles that took off (the trajectory's), in row order
    took_off: list[int] = field(default_factory=list)
    #: every vehicle we armed, at the end: "landed" (heard, disarmed), "armed" (heard,
    #: still armed) or "silent" (not heard for the link timeout: its state is unknown)
    end_states: dict[int, str] = field(default_factory=dict)
    #: pairs that came closer than the safety radius, from the controller's telemetry
    separation_breaches: list[dict[str, Any]] = field(default_factory=list)
    #: why the simulator (stub or PX4 SITL) died mid-flight, "" if it did not
    simulator_died: str = ""
    drops: list[supervisor.Drop] = field(default_factory=list)
    leader_changes: list[dict[str, Any]] = field(default_factory=list)
    core_events: list[Event] = field(default_factory=list)  # as the control core gave them
    late_ticks: int = 0  # control ticks that fell a whole period behind
    worst_tick_lag: float = 0.0  # vehicle s: the longest stall of the control loop
    final_formation_error: float = math.inf  # of the vehicles still in the formation
    t_end: float = 0.0
    #: a followed target's positions, (t, x, y) at the trajectory's interval
    followed: list[tuple[float, float, float]] = field(default_factory=list)
    #: each leg begun, as :meth:`swarm_ctl.flight.legs.LegRecord.fields`
    legs: list[dict[str, Any]] = field(default_factory=list)
    #: the pre-flight check's verdicts, once it has run
    preflight: CheckReport | None = None
    #: the pre-flight check stopped the mission: too few vehicles ready, or wrong ids
    not_ready: bool = False


class FlightLogLike(Protocol):
    """What the flight needs of a log (see :mod:`swarm_ctl.record.flight_log`)."""

    def event(self, kind: str, t: float, **fields: Any) -> None: ...
    def states(
        self,
        t: float,
        vehicle_ids: Sequence[int],
        pos: FloatArray,
        vel: FloatArray,
        leader_vehicle_id: int | None,
    ) -> None: ...
    def flush(self) -> None: ...


def _security_line(kind: str, f: dict[str, Any]) -> str:
    """The operator's line for the first report of a security event."""
    who = f"vehicle {f['vehicle']}" if "vehicle" in f else f"system {f.get('system_id')}"
    if kind == "spoof_suspected":
        return f"{who}: messages from a second address {f['address']} (ignored)"
    if kind == "unsigned_rejected":
        return f"{who}: unsigned or wrongly signed messages (ignored)"
    if kind == "foreign_ack":
        return f"{who} acknowledged command {f['command']} that somebody else sent"
    if kind == "implausible_position":
        return f"{who}: position jumped {f['jump']} m (not used)"
    return f"{kind}: {who}"


class Journal:
    """The flight's log, result and operator message, written from vehicle rows."""

    def __init__(
        self,
        log: FlightLogLike,
        clock: VehicleClock,
        vehicle_ids: Sequence[int],
        viewers: Sequence[Viewer] = (),
    ) -> None:
        self.log = log
        self.viewers = viewers
        self.clock = clock
        self.vehicle_ids = vehicle_ids  # row → the mission's vehicle id
        self.result = FlightResult(ok=False, phase=Phase.CONNECT)
        self.message = ""  # the last thing worth telling the operator

    def event(self, kind: str, **fields: Any) -> None:
        """An event at the vehicles' time now."""
        self.write(kind, self.clock.now(), **fields)

    def write(self, kind: str, t: float, **fields: Any) -> None:
        """An event at vehicle time ``t``: to the log, then to every viewer."""
        self.log.event(kind, t, **fields)
        for viewer in self.viewers:
            viewer.event(kind, t, fields)

    def phase(self, phase: Phase, **fields: Any) -> None:
        self.message = f"phase {phase}"
        self.event("phase", phase=str(phase), **fields)

    def refusal(self, row: int, exc: BaseException, left_on_ground: bool = False) -> None:
        """A vehicle said no (or said nothing) to a command."""
        self.event("refusal", vehicle=self.vehicle_ids[row], message=str(exc))
        if left_on_ground:
            self.message = f"left on the ground: {exc}"

    def drop(self, drop: supervisor.Drop) -> None:
        self.result.drops.append(drop)
        self.message = f"vehicle {drop.vehicle_id} dropped: {drop.reason}"
        self.write("drop", drop.t, vehicle=drop.vehicle_id, reason=drop.reason, action=drop.action)

    def strangers(self, reports: Sequence[dict[str, Any]]) -> None:
        """System ids a shared link carries that the mission does not put there (never
        flown): ``unknown_system`` with link, system_id, component_id, messages, first."""
        for fields in reports:
            self.event("unknown_system", **fields)
            if fields["first"]:
                self.message = (
                    f"unknown system {fields['system_id']} on link {fields['link']} (ignored)"
                )

    def security(self, reports: Sequence[tuple[str, dict[str, Any]]]) -> None:
        """Who else speaks for a vehicle, as :meth:`Swarm.security_reports` gives it
        (``spoof_suspected``, ``unsigned_rejected``, ``foreign_ack``,
        ``implausible_position``): none of it was folded in or obeyed by the controller."""
        for kind, fields in reports:
            self.event(kind, **fields)
            if fields.get("first"):
                self.message = _security_line(kind, fields)

    def envelope(self, t: float, events: Sequence[dict[str, Any]]) -> None:
        for fields in events:
            self.write("envelope", t, **fields)

    def core_event(self, ev: Event) -> None:
        """A leader change or formation event of the control law."""
        t = self.clock.now()
        self.result.core_events.append(ev)
        if isinstance(ev, LeaderChanged):
            old = self.vehicle_ids[ev.old] if ev.old >= 0 else None
            new = self.vehicle_ids[ev.new] if ev.new >= 0 else None
            change = {"t": t, "old": old, "new": new, "reason": ev.reason}
            self.result.leader_changes.append(change)
            self.message = f"leader {old} → {new} ({ev.reason})"
            self.write("leader_change", t, old=old, new=new, reason=ev.reason)
        elif isinstance(ev, FormationReached):
            if self.result.formation_reached_at is None:
                self.result.formation_reached_at = t
            self.write("formation", t, state="reached")
        elif isinstance(ev, FormationLost):
            self.write("formation", t, state="lost")
