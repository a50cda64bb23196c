"""Pre-flight rules: may each vehicle take off? Pure: a telemetry snapshot in, verdicts out.

``swarm-ctl check`` and ``fly`` (before it arms anything) gather one
:class:`VehicleState` per vehicle over MAVLink (:mod:`swarm_ctl.flight.check`) and ask
:func:`judge` for a :class:`Verdict` each: READY, or every reason it is not. The rules,
in the order the table shows them (docs/preflight.md):

- link: a HEARTBEAT from the expected system id, component 1 (the autopilot), PX4;
- not armed already (somebody else would be flying it);
- health: the SYS_STATUS sensors MAVSDK requires present, enabled and healthy, and
  PX4's pre-arm bit (PREARM_CHECK: arming would pass every PX4 check now);
- home known (the vehicle is placed in the mission frame);
- GPS: GPS_RAW_INT fix 3D or better with at least :data:`MIN_SATELLITES`;
- battery at ``flight.min_battery`` or more;
- the mission's start position inside ``flight.geofence.polygon``, and the vehicle
  standing there: inside the fence, within ``flight.start_tolerance`` of its start;
- parameters: each of ``flight.px4_params`` readable (``fly`` sets it after the check:
  a different value is a note, "will be set: now X → Y", never a refusal); the speed and
  acceleration limits the mission needs (MPC_XY_VEL_MAX ≥ ``limits.max_speed``,
  MPC_ACC_HOR_MAX ≥ ``limits.max_accel``) are a note when lower (the vehicle lags).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.safety.arrays import FloatArray
from swarm_ctl.safety.polygon import points_in_polygon

if TYPE_CHECKING:
    from swarm_ctl.mission import Mission

#: The worst GPS fix a vehicle may take off with (GPS_RAW_INT.fix_type).
MIN_FIX_TYPE = mavlink2.GPS_FIX_TYPE_3D_FIX
#: Satellites a vehicle must see: PX4's EKF2_REQ_NSATS default (6, as PX4 SITL reports
#: it), below which PX4's EKF does not start using GPS.
MIN_SATELLITES = 6
#: The PX4 parameter that must be at least the mission's limit for each limit.
LIMIT_PARAMS = ("MPC_XY_VEL_MAX", "MPC_ACC_HOR_MAX")

#: The table's columns, left to right.
COLUMNS = (
    "vehicle",
    "link",
    "system",
    "health",
    "home",
    "gps",
    "battery",
    "position",
    "fence",
    "params",
    "verdict",
)
_DASH = "–"
#: The sensors fleet.HEALTH_REQUIRED names, as the table names them.
_SENSOR_NAMES = {
    mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO: "gyro",
    mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL: "accelerometer",
    mavlink2.MAV_SYS_STATUS_SENSOR_3D_MAG: "magnetometer",
    mavlink2.MAV_SYS_STATUS_SENSOR_GPS: "GPS",
}


@dataclass(frozen=True)
class Rules:
    """What the mission asks of every vehicle before take-off."""

    system_ids: tuple[int, ...]
    starts: FloatArray  # (N, 2) east/north, the mission's start positions
    fence: FloatArray | None  # flight.geofence.polygon, (M, 2), or None
    min_battery: float
    start_tolerance: float
    sets: Mapping[str, float]  # flight.px4_params: fly sets them after the check
    needs: Mapping[str, float]  # parameter → the least value the mission's limits need

    @classmethod
    def from_mission(cls, mission: Mission) -> Rules:
        polygon = mission.flight.geofence.polygon
        limits = mission.limits
        return cls(
            system_ids=tuple(mission.system_ids()),
            starts=mission.start_positions(),
            fence=None if polygon is None else np.asarray(polygon, dtype=np.float64),
            min_battery=mission.flight.min_battery,
            start_tolerance=mission.flight.start_tolerance,
            sets=dict(mission.flight.px4_params),
            needs=dict(zip(LIMIT_PARAMS, (limits.max_speed, limits.max_accel), strict=True)),
        )

    @property
    def params(self) -> tuple[str, ...]:
        """Every parameter the check reads: the ones fly sets, then the limits."""
        return (*self.sets, *(name for name in self.needs if name not in self.sets))


@dataclass(frozen=True)
class VehicleState:
    """What the ground station heard of one vehicle during the check (one table row).

    ``link_error`` is why the link never answered as it should (silent, another system
    id, not PX4); then nothing else was heard. ``params`` maps each parameter read to
    its value, or to why it could not be read.
    """

    vehicle_id: int
    link: str
    link_error: str | None = None
    system_id: int = 0  # heard in HEARTBEAT (the expected one once connected), else 0
    foreign: tuple[int, ...] = ()  # other system ids heard on the link
    component: int = mavlink2.MAV_COMP_ID_AUTOPILOT1
    autopilot: int = -1
    armed: bool = False
    mode: str = ""
    sys_status: bool = False  # a SYS_STATUS came
    sensor_faults: int = 0  # HEALTH_REQUIRED bits not present, enabled and healthy
    prearm: bool = False
    home: bool = False
    gps_fix: int = -1  # GPS_RAW_INT fix_type, -1 never heard
    satellites: int = -1
    battery: float = math.nan  # remaining fraction, NaN unknown
    position: tuple[float, float] = (math.nan, math.nan)  # east/north, mission frame
    texts: tuple[str, ...] = ()  # STATUSTEXT heard during the check (PX4's reasons)
    params: Mapping[str, float | str] = field(default_factory=dict)


@dataclass(frozen=True)
class Verdict:
    """One vehicle judged: the table cells, why it may not fly, and what to know."""

    vehicle_id: int
    cells: dict[str, str]
    problems: tuple[str, ...]
    notes: tuple[str, ...] = ()

    @property
    def ready(self) -> bool:
        return not self.problems

    @property
    def reason(self) -> str:
        """The problems as one line (empty when ready)."""
        return "; ".join(self.problems)


def judge(rules: Rules, states: Sequence[VehicleState]) -> list[Verdict]:
    """A verdict per vehicle, in mission order (``states[i]`` is vehicle row ``i``)."""
    return [_judge_one(rules, i, state) for i, state in enumerate(states)]


def _judge_one(rules: Rules, i: int, s: VehicleState) -> Verdict:
    cells = dict.fromkeys(COLUMNS, _DASH)
    cells["vehicle"], cells["link"] = str(s.vehicle_id), s.link
    problems: list[str] = []
    start = (float(rules.starts[i, 0]), float(rules.starts[i, 1]))
    problems += _start_outside(rules, start, cells)
    cells["system"] = _system(s)
    if s.link_error is not None:
        return _verdict(s.vehicle_id, cells, [s.link_error, *problems], ())
    for rule in (_armed, _health, _home, _gps, _battery):
        problems += rule(rules, s, cells)
    problems += _position(rules, s, start, cells)
    param_problems, notes = _params(rules, s, cells)
    return _verdict(s.vehicle_id, cells, problems + param_problems, notes)


def _system(s: VehicleState) -> str:
    """Who answered: system/component and autopilot, another id, or nobody."""
    if s.system_id == 0:
        return f"answers as {_ids(s.foreign)}" if s.foreign else "silent"
    autopilot = "PX4" if s.autopilot == mavlink2.MAV_AUTOPILOT_PX4 else f"autopilot {s.autopilot}"
    return f"{s.system_id}/{s.component} {autopilot}"


def _verdict(
    vehicle_id: int, cells: dict[str, str], problems: list[str], notes: Sequence[str]
) -> Verdict:
    cells["verdict"] = "READY" if not problems else "NOT READY: " + "; ".join(problems)
    return Verdict(vehicle_id, cells, tuple(problems), tuple(notes))


def _armed(rules: Rules, s: VehicleState, cells: dict[str, str]) -> list[str]:
    if not s.armed:
        return []
    return [f"already armed (in {s.mode or 'an unknown mode'}): somebody else is flying it"]


def _health(rules: Rules, s: VehicleState, cells: dict[str, str]) -> list[str]:
    if not s.sys_status:
        cells["health"] = "unknown"
        return ["no SYS_STATUS: health unknown"]
    out = []
    bad = [name for bit, name in _SENSOR_NAMES.items() if s.sensor_faults & bit]
    if bad:
        out.append(f"sensors not healthy: {', '.join(bad)}")
    if not s.prearm:
        why = ": " + "; ".join(s.texts) if s.texts else " (SYS_STATUS PREARM_CHECK clear)"
        out.append(f"PX4's pre-arm check fails{why}")
    cells["health"] = "ok" if not out else ("sensors" if bad else "pre-arm")
    return out


def _home(rules: Rules, s: VehicleState, cells: dict[str, str]) -> list[str]:
    cells["home"] = "yes" if s.home else "no"
    return [] if s.home else ["home position unknown (no HOME_POSITION or GPS_GLOBAL_ORIGIN)"]


def _fix_name(fix: int) -> str:
    entry = mavlink2.enums["GPS_FIX_TYPE"].get(fix)
    if entry is None:
        return str(fix)
    return str(entry.name).removeprefix("GPS_FIX_TYPE_").replace("_FIX", "").replace("_", " ")


def _gps(rules: Rules, s: VehicleState, cells: dict[str, str]) -> list[str]:
    if s.gps_fix < 0:
        cells["gps"] = "unknown"
        return ["no GPS_RAW_INT: GPS fix unknown"]
    sats = "?" if s.satellites < 0 else str(s.satellites)
    cells["gps"] = f"{_fix_name(s.gps_fix)}, {sats} sat"
    out = []
    if s.gps_fix < MIN_FIX_TYPE:
        out.append(f"GPS fix {_fix_name(s.gps_fix)}, needs {_fix_name(MIN_FIX_TYPE)} or better")
    if s.satellites < MIN_SATELLITES:
        out.append(f"GPS sees {sats} satellites, needs {MIN_SATELLITES}")
    return out


def _battery(rules: Rules, s: VehicleState, cells: dict[str, str]) -> list[str]:
    if not math.isfinite(s.battery):
        cells["battery"] = "unknown"
        return ["battery level unknown (SYS_STATUS/BATTERY_STATUS say -1)"]
    cells["battery"] = f"{s.battery:.0%}"
    if s.battery >= rules.min_battery:
        return []
    return [f"battery {s.battery:.0%} below flight.min_battery {rules.min_battery:.0%}"]


def _start_outside(rules: Rules, start: tuple[float, float], cells: dict[str, str]) -> list[str]:
    """The mission's own start outside the fence: a mission error, reported per vehicle."""
    if rules.fence is None:
        cells["fence"] = "none"
        return []
    if _inside(rules.fence, start):
        cells["fence"] = "inside"
        return []
    cells["fence"] = "start outside"
    return [f"start ({start[0]:g}, {start[1]:g}) is outside flight.geofence.polygon"]


def _inside(polygon: FloatArray, point: tuple[float, float]) -> bool:
    return bool(points_in_polygon(np.array([point]), polygon)[0])


def _position(
    rules: Rules, s: VehicleState, start: tuple[float, float], cells: dict[str, str]
) -> list[str]:
    x, y = s.position
    if not (math.isfinite(x) and math.isfinite(y)):
        cells["position"] = "unknown"
        return [] if not s.home else ["position unknown (no LOCAL_POSITION_NED)"]
    off = math.hypot(x - start[0], y - start[1])
    cells["position"] = f"{off:.1f} m off start"
    out = []
    if off > rules.start_tolerance:
        out.append(
            f"stands at ({x:.1f}, {y:.1f}), {off:.1f} m from its start ({start[0]:g}, "
            f"{start[1]:g}); flight.start_tolerance is {rules.start_tolerance:g} m"
        )
    if rules.fence is not None and not _inside(rules.fence, (x, y)):
        cells["fence"] = "outside"
        out.append(f"stands at ({x:.1f}, {y:.1f}), outside flight.geofence.polygon")
    return out


def _params(rules: Rules, s: VehicleState, cells: dict[str, str]) -> tuple[list[str], list[str]]:
    """Problems (a parameter fly must set cannot be read) and notes (what will change)."""
    problems, notes = [], []
    for name, wanted in rules.sets.items():
        now = s.params.get(name, "not read")
        if isinstance(now, str):
            problems.append(f"{name} cannot be read ({now}), so fly cannot set it")
        elif not math.isclose(now, wanted, rel_tol=1e-6, abs_tol=1e-6):
            notes.append(f"{name} will be set: now {now:g} → {wanted:g}")
    for name, least in rules.needs.items():
        value = rules.sets.get(name, s.params.get(name))
        if isinstance(value, float | int) and value < least:
            notes.append(
                f"{name} = {value:g} is below the mission's {least:g}: the vehicle will not "
                "follow faster commands (set flight.px4_params)"
            )
    to_set = sum(" will be set: " in note for note in notes)
    lags = len(notes) - to_set
    summary = ["unreadable"] if problems else [f"{to_set} to set"] if to_set else ["ok"]
    cells["params"] = ", ".join(summary + ([f"{lags} low"] if lags else []))
    return problems, notes


def table(verdicts: Sequence[Verdict]) -> str:
    """The verdicts as a plain-text table (one row per vehicle), then the notes that
    several vehicles share once, with the vehicles they concern."""
    rows = [list(COLUMNS)] + [[v.cells[c] for c in COLUMNS] for v in verdicts]
    widths = [max(len(row[k]) for row in rows) for k in range(len(COLUMNS) - 1)]
    lines = [
        "  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=False)) + "  " + row[-1]
        for row in rows
    ]
    grouped: dict[str, list[int]] = {}
    for v in verdicts:
        for note in v.notes:
            grouped.setdefault(note, []).append(v.vehicle_id)
    for note, ids in grouped.items():
        lines.append(f"  vehicle{'s' if len(ids) > 1 else ''} {_ids(ids)}: {note}")
    return "\n".join(lines)


def _ids(ids: Sequence[int]) -> str:
    return ", ".join(str(i) for i in ids)


def summary(verdicts: Sequence[Verdict], problems: Sequence[str] = ()) -> str:
    """One line: how many are ready, and the swarm-wide problems (duplicate ids)."""
    ready = sum(v.ready for v in verdicts)
    line = f"{ready} of {len(verdicts)} vehicles ready"
    if problems:
        line += "; " + "; ".join(problems)
    return line
