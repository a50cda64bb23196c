"""How a flight ended, as one exit code and one line: the judgement of ``swarm-ctl fly``.

The sequence flies and records (:class:`~swarm_ctl.flight.journal.FlightResult`); this
module is the one place that says what the record means. A flight succeeds (exit 0)
only when every vehicle that took off is landed and disarmed, nothing collided (in the
simulator's ground truth, or in the controller's own separation record) and the
formation was reached at the target. Anything else gets its own code, and every
finding is named on the last line, in ``events.jsonl`` (``outcome``) and in
``metrics.json`` (``outcome``). The table is in the README ("Exit codes").
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # the CLI imports this module for its codes: keep it light
    from swarm_ctl.flight.journal import FlightResult
    from swarm_ctl.safety.result import Intervention


class Exit(IntEnum):
    """``swarm-ctl``'s exit codes."""

    OK = 0  # landed and disarmed, no collision, formation reached
    ERROR = 1  # an internal error (a bug): the traceback says where
    BAD_INPUT = 2  # a bad mission file or command line: nothing was started
    NOT_FORMED = 3  # flown and landed, but the formation was not reached at the target
    COLLISION = 4  # two vehicles, or a vehicle and an obstacle, closer than the safety radius
    NOT_DOWN = 5  # a vehicle we armed is still armed (in the air, or on the ground)
    LOST = 6  # a vehicle that took off is silent at the end: its state is unknown
    ABORTED = 7  # the mission was cut short: operator, signal, timeout, too few vehicles
    SIM_DIED = 8  # the bundled stub or PX4 SITL died while the vehicles flew
    NOT_STARTED = 9  # nothing took off: pre-flight refused, ports in use, simulator down


#: ``swarm-ctl check``'s exit code when a vehicle is not ready (0: all ready).
CHECK_NOT_READY = 3

#: What each code means, for the help text and the docs.
MEANING: dict[Exit, str] = {
    Exit.OK: "every vehicle that took off landed and disarmed, no collision, formation reached",
    Exit.ERROR: "internal error (a bug; the traceback says where)",
    Exit.BAD_INPUT: "bad mission file or command line (one line per problem)",
    Exit.NOT_FORMED: "the formation was not reached at the target",
    Exit.COLLISION: "a collision or separation breach (closer than the safety radius)",
    Exit.NOT_DOWN: "a vehicle is still armed at the end (in the air or on the ground)",
    Exit.LOST: "a vehicle that took off is silent at the end (its state is unknown)",
    Exit.ABORTED: "aborted: operator, signal, flight timeout or too few vehicles",
    Exit.SIM_DIED: "the bundled stub or PX4 SITL died mid-flight",
    Exit.NOT_STARTED: "nothing took off (pre-flight refused, ports in use, simulator down)",
}

#: The verdict's first words on the last line.
HEADLINE: dict[Exit, str] = {
    Exit.OK: "done",
    Exit.ERROR: "internal error",
    Exit.BAD_INPUT: "bad input",
    Exit.NOT_FORMED: "formation not reached",
    Exit.COLLISION: "collision",
    Exit.NOT_DOWN: "vehicle still armed",
    Exit.LOST: "vehicle lost",
    Exit.ABORTED: "aborted",
    Exit.SIM_DIED: "simulator died",
    Exit.NOT_STARTED: "not started",
}

#: When several findings apply, the exit code is the first of them in this order: what
#: endangers people first, the cause before its consequences (a dead simulator silences
#: every vehicle), a mission cut short before a formation it never had time to reach.
PRECEDENCE = (
    Exit.COLLISION,
    Exit.SIM_DIED,
    Exit.LOST,
    Exit.NOT_DOWN,
    Exit.ABORTED,
    Exit.NOT_STARTED,
    Exit.NOT_FORMED,
)

LANDED, ARMED, SILENT = "landed", "armed", "silent"


@dataclass(frozen=True)
class Finding:
    """One thing that went wrong, with the code it stands for."""

    code: Exit
    text: str


@dataclass(frozen=True)
class Outcome:
    """The verdict: an exit code, what was found, and what went right."""

    code: Exit
    findings: tuple[Finding, ...] = ()
    summary: str = ""  # what went right, for the success line

    @property
    def name(self) -> str:
        return self.code.name.lower()

    @property
    def ok(self) -> bool:
        return self.code is Exit.OK

    def reasons(self) -> str:
        return "; ".join(f.text for f in self.findings) or self.summary

    def line(self, mission: str, log_dir: object) -> str:
        """The last line ``fly`` prints: what happened, the code, where the log is."""
        head = HEADLINE[self.code]
        return f"mission {mission}: {head}: {self.reasons()} (exit {self.code:d}, log in {log_dir})"

    def as_dict(self) -> dict[str, Any]:
        """For ``events.jsonl`` and ``metrics.json``."""
        return {
            "code": int(self.code),
            "name": self.name,
            "reasons": [{"code": f.code.name.lower(), "text": f.text} for f in self.findings],
            "summary": self.reasons(),
        }


def judge(
    result: FlightResult,
    stub_report: Mapping[str, Any] | None = None,
    vehicle_of_system: Mapping[int, int] | None = None,
) -> Outcome:
    """The verdict on a flight from its record and, with a simulator, its ground truth.

    ``vehicle_of_system`` maps the stub's ids (MAVLink system ids) to mission ids.
    """
    from swarm_ctl.flight.journal import Phase  # here: the CLI imports the codes alone

    ids = dict(vehicle_of_system or {})
    findings = [
        *_collisions(stub_report, ids),
        *_separation(result),
        *_fell(result),
        *_simulator(result),
        *_end_states(result),
        *_cut_short(result, Phase.ABORT),
        *_formation(result, Phase.DONE),
    ]
    if not findings:
        return Outcome(Exit.OK, (), _success(result))
    code = min((f.code for f in findings), key=PRECEDENCE.index)
    ordered = sorted(findings, key=lambda f: PRECEDENCE.index(f.code))
    return Outcome(code, tuple(ordered))


def _collisions(report: Mapping[str, Any] | None, ids: Mapping[int, int]) -> list[Finding]:
    """Contacts in the stub's ground truth (``sitl_stub.report``: sysids, obstacle index)."""
    out = []
    for c in (report or {}).get("collisions", []):
        a = ids.get(int(c["a"]), int(c["a"]))
        if c["kind"] == "vehicle":
            who = f"vehicles {a} and {ids.get(int(c['b']), int(c['b']))}"
        else:
            who = f"vehicle {a} and obstacle {int(c['b'])}"
        out.append(
            Finding(
                Exit.COLLISION,
                f"collision of {who} at t={float(c['t_start']):.1f} s, "
                f"{float(c['min_distance']):.2f} m apart (simulator ground truth)",
            )
        )
    return out


def _separation(result: FlightResult) -> list[Finding]:
    return [
        Finding(
            Exit.COLLISION,
            f"vehicles {b['a']} and {b['b']} came {b['distance']:.2f} m apart from "
            f"t={b['t']:.1f} s, inside the safety radius {b['limit']:g} m (telemetry)",
        )
        for b in result.separation_breaches
    ]


def _fell(result: FlightResult) -> list[Finding]:
    """Vehicles the supervisor saw disarmed while the swarm flew (it watches only from
    the climb to the end of the hold, when every vehicle it keeps is in the air): a
    multicopter disarmed in the air falls, whoever sent the DISARM (a forged one too)."""
    return [
        Finding(
            Exit.COLLISION,
            f"vehicle {d.vehicle_id} was disarmed in flight at t={d.t:.1f} s: it fell",
        )
        for d in result.drops
        if d.reason == "disarmed"
    ]


def _simulator(result: FlightResult) -> list[Finding]:
    if not result.simulator_died:
        return []
    return [Finding(Exit.SIM_DIED, result.simulator_died)]


def _end_states(result: FlightResult) -> list[Finding]:
    took_off = set(result.took_off)
    out = []
    for vehicle, state in result.end_states.items():
        if state == SILENT and vehicle in took_off:
            out.append(
                Finding(Exit.LOST, f"vehicle {vehicle} is silent at the end: not known landed")
            )
        elif state == SILENT:  # armed by us on the ground, then nothing more was heard
            out.append(
                Finding(
                    Exit.NOT_DOWN,
                    f"vehicle {vehicle} may still be armed on the ground (silent since it armed)",
                )
            )
        elif state == ARMED:
            where = "in the air or on the ground" if vehicle in took_off else "on the ground"
            out.append(Finding(Exit.NOT_DOWN, f"vehicle {vehicle} is still armed ({where})"))
    return out


def _cut_short(result: FlightResult, abort: str) -> list[Finding]:
    if result.phase != abort:
        return []
    code = Exit.ABORTED if result.took_off else Exit.NOT_STARTED
    return [Finding(code, result.reason or "aborted")]


def _formation(result: FlightResult, done: str) -> list[Finding]:
    if result.phase != done or result.formed:
        return []
    where = "at the target" if result.arrived else "(the leader never reached the target)"
    return [Finding(Exit.NOT_FORMED, f"the formation was not reached {where}")]


def _success(result: FlightResult) -> str:
    landed = sum(result.end_states.get(v) == LANDED for v in result.took_off)
    text = f"formation reached, {landed} vehicles landed and disarmed"
    for d in result.drops:
        text += f"; vehicle {d.vehicle_id} left the formation ({d.reason})"
    return text


def end_states(
    vehicle_ids: Sequence[int], armed_by_us: np.ndarray, armed: np.ndarray, heard: np.ndarray
) -> dict[int, str]:
    """Each vehicle we armed, as the telemetry leaves it: landed, armed or silent."""
    out = {}
    for i in np.flatnonzero(armed_by_us).tolist():
        state = SILENT if not heard[i] else ARMED if armed[i] else LANDED
        out[int(vehicle_ids[i])] = state
    return out


@dataclass
class SeparationRecord:
    """The controller's own collision record: pairs of heard vehicles that came closer
    than the safety radius in 3-D, counted once per episode (as the pair enters).

    It reads the separation interventions the envelope reports each period (every pair
    inside ``min_separation``, which the mission keeps at or above the safety radius),
    so it costs nothing where nobody is close.
    """

    vehicle_ids: Sequence[int]
    safety_radius: float
    breaches: list[dict[str, Any]] = field(default_factory=list)
    _inside: dict[tuple[int, int], dict[str, Any]] = field(default_factory=dict)

    def update(self, t: float, interventions: Sequence[Intervention], heard: np.ndarray) -> None:
        """One control period's interventions (every period: a pair that no longer
        appears has left, and its next approach is a new episode)."""
        if not interventions and not self._inside:
            return
        now: dict[tuple[int, int], dict[str, Any]] = {}
        for iv in interventions:
            if iv.kind != "separation" or iv.other is None or iv.value >= self.safety_radius:
                continue
            if not (heard[iv.vehicle] and heard[iv.other]):
                continue  # a silent vehicle's position is its last known, not where it is
            pair = (min(iv.vehicle, iv.other), max(iv.vehicle, iv.other))
            distance = round(float(iv.value), 3)
            open_breach = self._inside.get(pair)
            if open_breach is None:
                open_breach = {
                    "t": round(t, 3),
                    "a": int(self.vehicle_ids[pair[0]]),
                    "b": int(self.vehicle_ids[pair[1]]),
                    "distance": distance,
                    "limit": self.safety_radius,
                }
                self.breaches.append(open_breach)
            open_breach["distance"] = min(open_breach["distance"], distance)  # the closest
            now[pair] = open_breach
        self._inside = now
