"""A finished flight's log directory, read for replay: mission, packets and events, all
on the vehicles' clock.

Time base. Log time is the controller's vehicle clock (:class:`swarm_ctl.clock.VehicleClock`:
0 when ``fly`` opened the links, then the vehicles' clock rate × wall seconds), the clock
of the events' ``t`` and of ``trajectory.csv``. Events keep their ``t``. Tlog stamps are
wall µs, so they are mapped: every TIMESYNC request we sent carries the vehicle clock
(``ts1``, ns) and was stamped on the wall clock as it went out. The clock's rate is
constant between its ``clock_rate`` events (measured before arming, moved in flight
only when the vehicles' rate drifts; each says at which ``t`` the rate changed, from
``previous`` to ``speed``), so the rule is one line per stretch, ``t = speed·(wall −
wall₀) + offset``, a least-squares line through the stretch's (wall, vehicle) pairs
(residual under 1 ms), or, for a stretch with fewer than two, a line of the event's speed
through its one pair or on from the stretch before. A log with fewer than two requests
(cut in its first second) uses the events' (``wall``, ``t``) pairs instead,
ms-resolution; with fewer than two of those, speed 1 through the one anchor there is (or
the first packet at 0). File order is the order things happened, so packet times are
made non-decreasing along the file.

Any problem with the directory is a :class:`ReplayError`: one line naming the file.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.mavlink.gcs import GCS_SYSTEM_ID
from swarm_ctl.mission import Mission, MissionError, load_mission
from swarm_ctl.record.flight_log import EVENTS, MISSION, TLOG
from swarm_ctl.record.tlog import Tlog, read_tlog

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


class ReplayError(Exception):
    """A log directory that cannot be replayed; the message is one line naming the file."""


@dataclass(frozen=True)
class LogEvent:
    """One line of ``events.jsonl``: vehicle time ``t``, ``kind``, the other fields."""

    t: float
    kind: str
    fields: dict[str, Any]
    wall: float  # s since the epoch (NaN if the line had none)


@dataclass(frozen=True)
class ClockFit:
    """The log's wall stamps on log time: ``vehicle = speeds[k]·(wall − wall0) +
    offsets[k]`` in stretch k, which begins at wall stamp ``starts[k]`` (the first at
    −∞): one stretch per rate the controller's clock ran at."""

    wall0: float
    speeds: tuple[float, ...]
    offsets: tuple[float, ...]
    starts: tuple[float, ...]
    anchors: int  # (wall, vehicle) pairs the lines were fitted to
    source: str  # "timesync", "events" or "none"
    residual: float  # largest |fit − anchor|, vehicle seconds

    @property
    def speed(self) -> float:
        """The rate of the last stretch: what the flight ran at after bring-up."""
        return self.speeds[-1]

    def vehicle(self, wall: FloatArray) -> FloatArray:
        """Vehicle seconds of wall stamps (s since the epoch)."""
        w = np.asarray(wall, dtype=float)
        k = np.searchsorted(np.asarray(self.starts), w, side="right") - 1
        return np.asarray(self.speeds)[k] * (w - self.wall0) + np.asarray(self.offsets)[k]


@dataclass(frozen=True)
class ReplayLog:
    """What a flight log directory holds, ready to fold.

    ``folded`` are the tlog packets that change what a viewer is shown, in file order,
    with ``t`` their log times and ``rows`` their vehicle rows: autopilot packets of the
    mission's vehicles, and our velocity setpoints (``setpoint``; ``velocity`` their
    local-NED vector, decoded here once) addressed to them. ``ticks`` are the positions
    in ``folded`` where a batch of setpoints begins that a control tick sent (see
    :func:`control_ticks`).
    """

    directory: Path
    mission: Mission
    tlog: Tlog
    events: tuple[LogEvent, ...]
    clock: ClockFit
    folded: IntArray
    rows: IntArray
    t: FloatArray
    setpoint: BoolArray
    velocity: FloatArray  # (F, 3), NaN where not a setpoint
    ticks: IntArray
    duration: float  # the last packet's or event's log time


def read_log(directory: str | Path) -> ReplayLog:
    """Read the log in ``directory``; :class:`ReplayError` (one line) if it cannot be."""
    directory = Path(directory)
    if not directory.is_dir():
        raise ReplayError(f"{directory}: no such log directory")
    mission = _mission(directory / MISSION)
    tlog = _tlog(directory / TLOG)
    events = read_events(directory / EVENTS)
    clock = fit_clock(tlog, events)
    folded, rows, setpoint, velocity, ticks = _plan(mission, tlog)
    t = np.maximum.accumulate(clock.vehicle(tlog.wall))
    duration = max([0.0, float(t[-1])] + [e.t for e in events])
    return ReplayLog(
        directory, mission, tlog, events, clock, folded, rows, t[folded], setpoint, velocity,
        ticks, duration,
    )  # fmt: skip


def _plan(
    mission: Mission, tlog: Tlog
) -> tuple[IntArray, IntArray, BoolArray, FloatArray, IntArray]:
    """The packets to fold and, per folded packet, its vehicle row, whether it is a
    setpoint and (if so) its velocity; where the control ticks' batches begin."""
    rows = _rows(mission, tlog)
    ours = np.flatnonzero(rows == _OURS)
    targets, velocity, stamps = _setpoints(tlog, ours, mission.system_ids())
    rows[ours] = targets
    kept = targets >= 0
    folded = np.flatnonzero(rows >= 0)
    at = np.searchsorted(folded, ours[kept])  # the kept setpoints' places in ``folded``
    setpoint = np.zeros(len(folded), bool)
    setpoint[at] = True
    vectors = np.full((len(folded), 3), np.nan)
    vectors[at] = velocity[kept]
    ticks = at[control_ticks(stamps[kept], targets[kept], velocity[kept])]
    return folded, rows[folded], setpoint, vectors, ticks


def _mission(path: Path) -> Mission:
    if not path.exists():
        raise ReplayError(f"{path}: missing (the flight log keeps the mission it flew)")
    try:
        return load_mission(path)
    except MissionError as exc:
        more = f" (and {len(exc.problems) - 1} more)" if len(exc.problems) > 1 else ""
        raise ReplayError(exc.problems[0] + more) from None


def _tlog(path: Path) -> Tlog:
    try:
        tlog = read_tlog(path)
    except FileNotFoundError:
        raise ReplayError(f"{path}: missing (no packets to replay)") from None
    except OSError as exc:
        raise ReplayError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if len(tlog) == 0:
        raise ReplayError(f"{path}: no complete MAVLink packet in {tlog.cut} bytes")
    return tlog


def read_events(path: Path) -> tuple[LogEvent, ...]:
    """Every event of ``events.jsonl``; a cut last line (a killed writer) is left out."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise ReplayError(f"{path}: missing (the flight log writes it with the tlog)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ReplayError(f"{path}: cannot read: {exc}") from None
    events: list[LogEvent] = []
    for number, line in enumerate(lines, 1):
        try:
            record = json.loads(line)
            events.append(_event(record, events[-1].t if events else 0.0))
        except (ValueError, TypeError, KeyError) as exc:
            if number == len(lines):
                break  # the line being written when the controller died
            raise ReplayError(f"{path}: line {number}: not an event ({exc})") from None
    return tuple(events)


def _event(record: Any, previous_t: float) -> LogEvent:
    """One parsed line; a ``t`` written as null (non-finite) takes the previous one's."""
    t = record["t"]
    fields = {k: v for k, v in record.items() if k not in ("t", "wall", "kind")}
    wall = record.get("wall")
    return LogEvent(
        t=float(t) if t is not None else previous_t,
        kind=str(record["kind"]),
        fields=fields,
        wall=datetime.fromisoformat(wall).timestamp() if isinstance(wall, str) else math.nan,
    )


def fit_clock(tlog: Tlog, events: tuple[LogEvent, ...]) -> ClockFit:
    """The wall → vehicle time rule of this log (see the module's docstring)."""
    wall, vehicle = _timesync_anchors(tlog)
    source = "timesync"
    pairs = np.array([(e.wall, e.t) for e in events if math.isfinite(e.wall)]).reshape(-1, 2)
    if len(wall) < 2 and len(pairs) >= 2:
        wall, vehicle, source = pairs[:, 0], pairs[:, 1], "events"
    if not len(wall):
        source = "none"
    wall0 = float(tlog.wall[0])
    breaks, speeds = _rate_changes(events)
    stretch = np.searchsorted(breaks, vehicle, side="right")
    fitted = [
        _line(wall[stretch == k] - wall0, vehicle[stretch == k], known)
        for k, known in enumerate(speeds)
    ]
    lines = _continued(fitted, breaks, speeds)
    starts = [-math.inf] + [
        wall0 + (t - line[1]) / line[0] for t, line in zip(breaks, lines[:-1], strict=True)
    ]
    fit = ClockFit(
        wall0,
        tuple(line[0] for line in lines),
        tuple(line[1] for line in lines),
        tuple(np.maximum.accumulate(starts).tolist()),
        len(wall),
        source,
        math.nan,
    )
    if not len(wall):
        return fit
    return replace(fit, residual=float(np.abs(fit.vehicle(wall) - vehicle).max()))


def _rate_changes(events: tuple[LogEvent, ...]) -> tuple[FloatArray, list[float]]:
    """Log times where the controller's clock changed rate, and the rate of each stretch
    they bound (the first stretch's: the first change's ``previous``, else 1)."""
    changes = [
        (e.t, float(e.fields["previous"]), float(e.fields["speed"]))
        for e in events
        if e.kind == "clock_rate"
        and isinstance(e.fields.get("previous"), int | float)
        and isinstance(e.fields.get("speed"), int | float)
        and e.fields["speed"] != e.fields["previous"]
        and e.fields["speed"] > 0
    ]
    speeds = [changes[0][1] if changes else 1.0] + [speed for _, _, speed in changes]
    return np.array([t for t, _, _ in changes], dtype=float), speeds


def _line(w: FloatArray, v: FloatArray, speed: float) -> tuple[float, float] | None:
    """(speed, offset) through these anchors: least squares with two or more, the known
    ``speed`` through one, unknown (None) with none."""
    if len(w) >= 2 and np.ptp(w) > 0:
        slope, offset = np.polyfit(w, v, 1)
        return float(slope), float(offset)
    if len(w):
        return speed, float(v[0] - speed * w[0])
    return None


def _continued(
    lines: list[tuple[float, float] | None], breaks: FloatArray, speeds: list[float]
) -> list[tuple[float, float]]:
    """Every stretch's line; one without anchors goes on from its neighbour at the time
    they meet (the one before, else the one after), at its own speed; none at all:
    speed 1 through (wall0, 0)."""
    out = list(lines)
    for k in range(1, len(out)):
        prev = out[k - 1]
        if out[k] is None and prev is not None:
            w = (breaks[k - 1] - prev[1]) / prev[0]
            out[k] = (speeds[k], float(breaks[k - 1] - speeds[k] * w))
    for k in range(len(out) - 2, -1, -1):
        after = out[k + 1]
        if out[k] is None and after is not None:
            w = (breaks[k] - after[1]) / after[0]
            out[k] = (speeds[k], float(breaks[k] - speeds[k] * w))
    return [line if line is not None else (1.0, 0.0) for line in out]


def _timesync_anchors(tlog: Tlog) -> tuple[FloatArray, FloatArray]:
    """(wall, vehicle) of every TIMESYNC request we sent (tc1 = 0, ts1 = our clock), one
    per request: the copies of one request sent on every link carry one ``ts1``, and the
    first copy's stamp is the closest to it."""
    ours = np.flatnonzero(
        (tlog.system == GCS_SYSTEM_ID) & (tlog.msgid == mavlink2.MAVLINK_MSG_ID_TIMESYNC)
    )
    pairs = []
    seen: set[int] = set()
    for k in ours:
        msg = tlog.decode(int(k))
        if msg is not None and msg.tc1 == 0 and msg.ts1 > 0 and msg.ts1 not in seen:
            seen.add(msg.ts1)
            pairs.append((float(tlog.wall[k]), msg.ts1 / 1e9))
    table = np.array(pairs, dtype=float).reshape(-1, 2)
    return table[:, 0], table[:, 1]


_SKIP, _OURS = -2, -1  # row codes: a packet replay does not fold; one of our setpoints


def _rows(mission: Mission, tlog: Tlog) -> IntArray:
    """Per packet: the vehicle row of an autopilot packet of the mission's vehicles,
    ``_OURS`` for our setpoints, ``_SKIP`` for everything else.

    The tlog does not say which link a packet came in on, so vehicles are told apart by
    system id alone: a mission whose system ids repeat (one link per vehicle) cannot be
    replayed from its tlog.
    """
    system_ids = mission.system_ids()
    if len(set(system_ids)) != len(system_ids):
        raise ReplayError(
            f"{tlog.path}: the mission's vehicles share system ids, and a tlog does not "
            "say which link a packet came in on"
        )
    row_of = np.full(256, _SKIP, dtype=np.int64)
    row_of[system_ids] = np.arange(len(system_ids))
    autopilot = tlog.component == mavlink2.MAV_COMP_ID_AUTOPILOT1
    rows = np.where(autopilot, row_of[tlog.system], _SKIP)
    ours = tlog.system == GCS_SYSTEM_ID
    setpoint = ours & (tlog.msgid == mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED)
    rows[ours] = _SKIP
    rows[setpoint] = _OURS
    return rows


def _setpoints(
    tlog: Tlog, packets: IntArray, system_ids: list[int]
) -> tuple[IntArray, FloatArray, IntArray]:
    """Target row (``_SKIP``: not a mission vehicle, or corrupt), local-NED velocity and
    ``time_boot_ms`` (our clock when sent) of each of our setpoint ``packets``."""
    row_of = {system: row for row, system in enumerate(system_ids)}
    rows = np.full(len(packets), _SKIP, dtype=np.int64)
    velocity = np.full((len(packets), 3), np.nan)
    stamps = np.zeros(len(packets), dtype=np.int64)
    for k, packet in enumerate(packets.tolist()):
        msg = tlog.decode(packet)
        if msg is not None and msg.target_system in row_of:
            rows[k] = row_of[msg.target_system]
            velocity[k] = (msg.vx, msg.vy, msg.vz)
            stamps[k] = msg.time_boot_ms
    return rows, velocity, stamps


def control_ticks(stamps: IntArray, rows: IntArray, velocity: FloatArray) -> IntArray:
    """Where the control ticks' batches of setpoints begin (indices into the setpoints).

    A batch is one send to every streaming vehicle, all stamped with the same
    ``time_boot_ms``. The streamer also re-sends the last batch when no tick has
    published for a period (PX4's proof of life): a batch equal to the one before it,
    vehicle for vehicle, is such a re-send, not a tick.
    """
    if len(stamps) == 0:
        return np.empty(0, dtype=np.int64)
    starts = np.flatnonzero(np.r_[True, np.diff(stamps) != 0])
    ends = np.r_[starts[1:], len(stamps)]
    ticks, previous = [], None
    for start, end in zip(starts.tolist(), ends.tolist(), strict=True):
        batch = (rows[start:end].tolist(), velocity[start:end].tolist())
        if batch != previous:
            ticks.append(start)
        previous = batch
    return np.array(ticks, dtype=np.int64)
