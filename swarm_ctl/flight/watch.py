"""``swarm-ctl watch``: follow live aircraft that somebody else flies, and show what the
mission's law makes of them.

Passive by construction: the links are opened in the Swarm's passive mode, so nothing
but the GCS heartbeat (``silent``: nothing at all) ever leaves this process; no arming,
mode change, setpoint, command or parameter request can, whoever asks. The telemetry is
folded into the fleet as in ``fly``; at the mission's control rate
:class:`~swarm_ctl.view.observe.FormationObserver` steps the law on it, and viewers get
a snapshot at 15 Hz (wall). What an operator must notice becomes an event, for every
viewer and (with a log directory) for ``events.jsonl`` beside a ``flight.tlog`` of the
whole link traffic: see :data:`EVENT_KINDS`.

Frames. A passive watcher cannot ask for HOME_POSITION or GPS_GLOBAL_ORIGIN. PX4 streams
HOME_POSITION on its own at 0.5 Hz, on its onboard and normal links alike, but
GPS_GLOBAL_ORIGIN only when the origin changes (its 1 Hz stream sends nothing at rest,
docs/px4-conformance.md; the stub does the same), and :class:`FleetState` places a
vehicle as soon as either has arrived. Until then its position is NaN, the law leaves it out, and
the snapshot lists it as ``dropped`` with the reason ``origin unknown``. Positions come
from LOCAL_POSITION_NED, which PX4 sends at 30 Hz on its onboard link (14540 + i) but at
only 1 Hz on a normal (ground-station, radio) link, and a passive watcher cannot raise it.

The heartbeat. It lets a router or a ``udpout`` vehicle learn where to send, but PX4
counts any GCS heartbeat as a ground-station connection: on an aircraft that hears no
other ground station, stopping ``watch`` then looks to PX4 like a lost data link, and
it runs its data-link-loss failsafe (NAV_DLL_ACT, if enabled). Watch such aircraft with
``silent``.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.clock import Ticker, VehicleClock
from swarm_ctl.flight import actions
from swarm_ctl.flight.journal import Journal
from swarm_ctl.flight.operator import OPERATOR_ACTIONS, OperatorChannel
from swarm_ctl.flight.sequence import SNAPSHOT_RATE
from swarm_ctl.flight.signals import stop_on_signals
from swarm_ctl.mavlink import px4_modes
from swarm_ctl.mavlink.fleet import ORIGIN_UNKNOWN, BoolArray, FleetState, IntArray
from swarm_ctl.mavlink.links import SITL_BASE_PORT, Link, LinkError, default_link, parse_link
from swarm_ctl.mavlink.signing import SigningKey
from swarm_ctl.mavlink.swarm import Swarm
from swarm_ctl.mission import Mission
from swarm_ctl.record.flight_log import FlightLog
from swarm_ctl.view.observe import FormationObserver
from swarm_ctl.view.snapshot import SwarmSnapshot
from swarm_ctl.view.viewer import Viewer, running

#: The snapshot phase while watching, and once the watch has ended.
PHASE, PHASE_DONE = "watch", "done"

#: What watch tells its viewers and events.jsonl, beyond the law's ``leader_change``
#: and ``formation`` and the ``phase`` lines at its start and end. Every vehicle event
#: carries ``vehicle`` (the mission's id).
EVENT_KINDS = {
    "link": "state heard (first: bool) or lost (silent_for, vehicle s)",
    "mode": "mode (PX4 name), previous (None at the first HEARTBEAT)",
    "arming": "state armed or disarmed (also at the first HEARTBEAT)",
    "failsafe": "state on or off, status (MAV_STATE: CRITICAL, EMERGENCY, ...)",
    "battery": "state critical or ok, remaining (fraction, None if unknown)",
    "text": "severity (MAV_SEVERITY name), text: a STATUSTEXT of the vehicle",
    "foreign": "system_id heard on the vehicle's link, expected (its system id)",
    "unknown_system": "link, system_id, component_id, messages, first: a system id a "
    "shared link carries that the mission does not put on it (not watched)",
}


@dataclass
class WatchOptions:
    """How to watch: who sees it, what may go out, when it ends."""

    #: plug-ins fed every snapshot and event (terminal, dashboard); started before the
    #: links open, stopped after they close
    viewers: Sequence[Viewer] = ()
    #: send nothing at all, not even the GCS heartbeat (see the module docstring)
    silent: bool = False
    #: vehicle seconds to watch; None: until ``stop`` is set (or a signal)
    duration: float | None = None
    stop: asyncio.Event | None = None
    #: SIGINT/SIGTERM set ``stop`` (the CLI); tests leave the process's signals alone
    signals: bool = False
    #: vehicle seconds per wall second: 1 for real aircraft, S for a stub at --speed S
    clock_speed: float = 1.0
    #: flight.tlog (everything in and out), events.jsonl, trajectory.csv; None: no log
    log_dir: Path | None = None
    mission_path: Path | None = None  # copied into the log directory
    #: ``--allow-commands``: the operator's hold/land/RTL/abort all reach the vehicles
    #: through this (COMMAND_LONG only); None: nothing but the heartbeat ever goes out
    operator: OperatorChannel | None = None
    #: MAVLink 2 signing: what goes out is signed, only what is signed with it is heard
    signing_key: SigningKey | None = None


@dataclass
class WatchOutcome:
    """What a watch saw, in the mission's vehicle ids."""

    reason: str  # "stopped" or "duration"
    t_end: float  # vehicle seconds watched
    heard: list[int]  # heard at least once
    not_heard: list[int]
    unlocated: list[int]  # heard, but never placed in the mission frame (origin unknown)
    events: dict[str, int]  # how many of each kind
    leader_changes: list[dict[str, Any]]
    formation_reached_at: float | None
    last: SwarmSnapshot  # the final snapshot (phase "done")
    log_dir: Path | None = None


def watch_links(
    mission: Mission, urls: Sequence[str] = (), base_port: int = SITL_BASE_PORT
) -> list[Link]:
    """The links to watch: ``urls`` (one per vehicle, in mission order), else the
    mission's, else PX4 SITL's (udpin on ``base_port`` + i). LinkError says what is wrong.
    """
    n = mission.vehicles.n
    if urls:
        if len(urls) != n:
            raise LinkError(f"{len(urls)} links given, the mission has {n} vehicles (one each)")
        links = [parse_link(url) for url in urls]
        _unique_on_each_link(links, mission)
        return links
    given = mission.links()
    if all(url is not None for url in given):
        return [parse_link(url) for url in given if url is not None]
    return [default_link(i, base_port) for i in range(n)]


def _unique_on_each_link(links: Sequence[Link], mission: Mission) -> None:
    """A link given to several vehicles carries them all: their system ids must differ."""
    owners: dict[tuple[Link, int], int] = {}
    ids = mission.vehicle_ids()
    for i, (link, system_id) in enumerate(zip(links, mission.system_ids(), strict=True)):
        owner = owners.setdefault((link, system_id), i)
        if owner != i:
            raise LinkError(
                f"--link {link} is given to vehicles {ids[owner]} and {ids[i]}, which both "
                f"have system id {system_id}: nothing could tell them apart on one link"
            )


async def watch(
    mission: Mission, links: Sequence[Link] | None, options: WatchOptions
) -> WatchOutcome:
    """Watch the mission's vehicles over ``links`` (None: :func:`watch_links`) until
    ``options`` says stop. Raises OSError naming a link that cannot be opened."""
    links = list(links) if links is not None else watch_links(mission)
    if len(links) != mission.vehicles.n:
        raise LinkError(f"{len(links)} links for the mission's {mission.vehicles.n} vehicles")
    observer = FormationObserver(mission, mission.vehicle_ids())
    # Load (first run: compile) the law before any link exists, as fly does.
    await asyncio.to_thread(observer.controller.warm_up)
    stop = options.stop or asyncio.Event()
    signals = stop_on_signals(stop) if options.signals else contextlib.nullcontext()
    async with running(options.viewers):
        with signals, contextlib.ExitStack() as files:
            log = None
            if options.log_dir is not None:
                log = files.enter_context(FlightLog(options.log_dir, options.mission_path))
            return await _watch_links(mission, links, options, observer, stop, log)


async def _watch_links(
    mission: Mission,
    links: list[Link],
    options: WatchOptions,
    observer: FormationObserver,
    stop: asyncio.Event,
    log: FlightLog | None,
) -> WatchOutcome:
    clock = VehicleClock(options.clock_speed)
    home = (mission.home.lat, mission.home.lon, mission.home.alt)
    swarm = Swarm(
        mission.vehicle_ids(),
        mission.system_ids(),
        links,
        home,
        clock,
        mission.flight.control_rate,
        tap=log.mavlink if log is not None else None,
        key=options.signing_key,
        max_speed=mission.limits.max_speed,
    )
    try:
        commands = options.operator is not None
        await swarm.open(passive=True, heartbeat=not options.silent, commands=commands)
        session = _Session(mission, swarm, observer, options, log)
        if options.operator is not None:
            options.operator.target = session
        return await session.run(stop)
    finally:
        await swarm.close()


class _NoLog:
    """The journal's log when watch keeps none."""

    def event(self, kind: str, t: float, **fields: Any) -> None:
        pass

    def states(self, *args: Any) -> None:
        pass

    def flush(self) -> None:
        pass


def _enum_name(enum: str, value: int, prefix: str) -> str:
    entry = mavlink2.enums[enum].get(value)
    return str(entry.name).removeprefix(prefix) if entry is not None else str(value)


@dataclass(frozen=True)
class Notice:
    """One thing an operator must notice about vehicle row ``row``."""

    row: int
    kind: str  # one of EVENT_KINDS
    fields: dict[str, Any]
    message: str  # for the status line, after "vehicle <id> "


@dataclass
class FleetNotices:
    """What changed in the fleet since the last look, as :class:`Notice` s.

    Pure and cheap (array comparisons), run at every control step. The link state comes
    from any message of the vehicle's autopilot; mode, arming, failsafe and battery
    from its HEARTBEAT and status, first reported at its first HEARTBEAT.
    """

    n: int
    link_ok: BoolArray = field(init=False)
    ever_heard: BoolArray = field(init=False)
    known: BoolArray = field(init=False)  # a HEARTBEAT came
    mode: IntArray = field(init=False)
    armed: BoolArray = field(init=False)
    failsafe: BoolArray = field(init=False)
    critical: BoolArray = field(init=False)
    _last_text: list[object] = field(init=False)
    _foreign: list[set[int]] = field(init=False)

    def __post_init__(self) -> None:
        n = self.n
        self.link_ok, self.ever_heard, self.known = (np.zeros(n, bool) for _ in range(3))
        self.armed, self.failsafe, self.critical = (np.zeros(n, bool) for _ in range(3))
        self.mode = np.full(n, -1, np.int64)
        self._last_text = [None] * n
        self._foreign = [set() for _ in range(n)]

    def update(self, fleet: FleetState, now: float, link_timeout: float) -> list[Notice]:
        """The notices since the last call (link first, then each vehicle's state)."""
        out = self._links(fleet, now, link_timeout)
        out += self._heartbeats(fleet)
        out += self._texts(fleet)
        out += self._foreigners(fleet)
        return out

    def _links(self, fleet: FleetState, now: float, link_timeout: float) -> list[Notice]:
        ok = fleet.link_ok(now, link_timeout)
        out = []
        for i in np.flatnonzero(ok != self.link_ok):
            row = int(i)
            if ok[row]:
                first = not self.ever_heard[row]
                what = "heard" if first else "heard again"
                out.append(Notice(row, "link", {"state": "heard", "first": first}, what))
            else:
                silent = float(now - fleet.heard[row])
                fields = {"state": "lost", "silent_for": silent}
                out.append(Notice(row, "link", fields, f"lost (silent {silent:.1f} s)"))
        self.ever_heard |= ok
        self.link_ok = ok
        return out

    def _heartbeats(self, fleet: FleetState) -> list[Notice]:
        """Mode, arming, failsafe and battery changes, compared as arrays: only the rows
        that changed cost Python time (a thousand vehicles at the control rate)."""
        known = fleet.heard_system_id != 0  # a HEARTBEAT has come
        first = known & ~self.known
        mode, armed = fleet.custom_mode, fleet.armed
        failsafe, critical = fleet.failsafe() & known, fleet.battery_critical() & known
        mode_changed = known & (mode != self.mode)  # the first HEARTBEAT: -1 before
        arming_changed = first | (known & (armed != self.armed))
        failsafe_changed = failsafe != self.failsafe
        battery_changed = critical != self.critical
        changed = mode_changed | arming_changed | failsafe_changed | battery_changed
        out = []
        for i in np.flatnonzero(changed):
            row = int(i)
            if mode_changed[row]:
                out.append(self._mode(fleet, row, bool(first[row])))
            if arming_changed[row]:
                state = "armed" if armed[row] else "disarmed"
                out.append(Notice(row, "arming", {"state": state}, state))
            if failsafe_changed[row]:
                out.append(self._failsafe(fleet, row, bool(failsafe[row])))
            if battery_changed[row]:
                out.append(self._battery(fleet, row, bool(critical[row])))
        self.known, self.mode, self.armed = known, mode.copy(), armed.copy()
        self.failsafe, self.critical = failsafe, critical
        return out

    def _mode(self, fleet: FleetState, row: int, first: bool) -> Notice:
        previous = None if first else px4_modes.mode_name(int(self.mode[row]))
        name = fleet.mode(row)
        return Notice(row, "mode", {"mode": name, "previous": previous}, f"mode {name}")

    def _failsafe(self, fleet: FleetState, row: int, on: bool) -> Notice:
        status = _enum_name("MAV_STATE", int(fleet.system_status[row]), "MAV_STATE_")
        fields = {"state": "on" if on else "off", "status": status}
        return Notice(row, "failsafe", fields, f"failsafe {'on' if on else 'off'} ({status})")

    def _battery(self, fleet: FleetState, row: int, critical: bool) -> Notice:
        remaining = float(fleet.battery[row])
        fields = {"state": "critical" if critical else "ok", "remaining": remaining}
        pct = f"{remaining:.0%}" if math.isfinite(remaining) else "unknown"
        return Notice(row, "battery", fields, f"battery {fields['state']} ({pct})")

    def _texts(self, fleet: FleetState) -> list[Notice]:
        out = []
        for row, texts in enumerate(fleet.texts):
            if not texts or texts[-1] is self._last_text[row]:
                continue
            fresh = []
            for entry in reversed(texts):  # newest first, back to the last one reported
                if entry is self._last_text[row]:
                    break
                fresh.append(entry)
            self._last_text[row] = texts[-1]
            for _, severity, text in reversed(fresh):
                name = _enum_name("MAV_SEVERITY", severity, "MAV_SEVERITY_")
                fields = {"severity": name, "text": text}
                out.append(Notice(row, "text", fields, f"says {text!r}"))
        return out

    def _foreigners(self, fleet: FleetState) -> list[Notice]:
        out = []
        for row, heard in enumerate(fleet.foreign):
            for system_id in sorted(heard - self._foreign[row]):
                expected = int(fleet.expected_system_ids[row])
                fields = {"system_id": system_id, "expected": expected}
                why = f"link hears system {system_id}, expects {expected} (wrong link order?)"
                out.append(Notice(row, "foreign", fields, why))
            self._foreign[row] |= heard
        return out


def unplaced(fleet: FleetState, now: float, link_timeout: float) -> dict[int, str]:
    """Rows the law cannot count and why, for the snapshot's ``dropped`` role."""
    heard = np.isfinite(fleet.heard)
    reasons = np.select(
        [
            ~heard,
            ~fleet.link_ok(now, link_timeout),
            fleet.origin_source == ORIGIN_UNKNOWN,
            ~np.isfinite(fleet.local[:, 0]),
        ],
        ["not heard", "link lost", "origin unknown", "no position yet"],
        "",
    )
    return {int(i): str(reasons[i]) for i in np.flatnonzero(reasons != "")}


class _EventCount:
    """A viewer of the journal's events that only counts them, for the outcome."""

    def __init__(self) -> None:
        self.counts: Counter[str] = Counter()

    async def start(self) -> None:
        pass

    def snapshot(self, snapshot: SwarmSnapshot) -> None:
        pass

    def event(self, kind: str, t: float, fields: Mapping[str, Any]) -> None:
        self.counts[kind] += 1

    async def stop(self) -> None:
        pass


class _Session:
    """One watch: the law, the notices and the trajectory at the control rate, and the
    viewers' snapshots at :data:`SNAPSHOT_RATE` (wall) beside it."""

    def __init__(
        self,
        mission: Mission,
        swarm: Swarm,
        observer: FormationObserver,
        options: WatchOptions,
        log: FlightLog | None,
    ) -> None:
        self.mission = mission
        self.swarm = swarm
        self.fleet = swarm.fleet
        self.clock = swarm.clock
        self.observer = observer
        self.options = options
        self.log = log
        self.ids = swarm.vehicle_ids
        self.count = _EventCount()
        viewers = [*options.viewers, self.count]
        self.journal = Journal(log if log is not None else _NoLog(), self.clock, self.ids, viewers)
        self.notices = FleetNotices(self.fleet.n)
        self.located = np.zeros(self.fleet.n, bool)  # ever placed in the mission frame
        self.link_timeout = mission.flight.link_timeout
        self.phase = PHASE
        self._last_states = -math.inf
        self._commands: set[asyncio.Task[None]] = set()  # operator commands in flight

    def operator(self, action: str) -> str:
        """An operator's command to every armed vehicle in contact (``--allow-commands``);
        the ACKs and refusals come back as events."""
        then = OPERATOR_ACTIONS[action] or self.mission.flight.abort_action
        rows = self.fleet.armed & self.fleet.link_ok(self.clock.now(), self.link_timeout)
        if not rows.any():
            raise ValueError("no armed vehicle in contact to command")
        self.journal.event("operator", action=action, then=then, vehicles=int(rows.sum()))
        task = asyncio.get_running_loop().create_task(self._command(rows, then))
        self._commands.add(task)
        task.add_done_callback(self._commands.discard)
        return f"{action} all: {then} sent to {int(rows.sum())} vehicles"

    async def _command(self, rows: BoolArray, action: str) -> None:
        for row, exc in (await actions.command_all(self.swarm, rows, action)).items():
            self.journal.refusal(row, exc)

    async def run(self, stop: asyncio.Event) -> WatchOutcome:
        links = [str(conn.link) for conn in self.swarm.conns]
        self.journal.event("phase", phase=PHASE, silent=self.options.silent, links=links)
        monitor = asyncio.create_task(self._monitor(), name="watch-monitor")
        try:
            reason = await self._loop(stop)
        finally:
            monitor.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await monitor
        self.phase = PHASE_DONE
        self.journal.event("phase", phase=PHASE_DONE, reason=reason)
        return self._outcome(reason, self._publish())

    async def _loop(self, stop: asyncio.Event) -> str:
        ticker = Ticker(self.clock, 1.0 / self.mission.flight.control_rate)
        end = self.options.duration if self.options.duration is not None else math.inf
        while True:
            t = await ticker.wait()
            if stop.is_set():
                return "stopped"
            if t >= end:
                return "duration"
            self._tick(t)

    def _tick(self, t: float) -> None:
        """Notices first (a vehicle is heard before it leads), then the law."""
        self.journal.strangers(self.swarm.stranger_reports())
        self.journal.security(self.swarm.security_reports())
        for notice in self.notices.update(self.fleet, t, self.link_timeout):
            vehicle = self.ids[notice.row]
            self.journal.event(notice.kind, vehicle=vehicle, **notice.fields)
            self.journal.message = f"vehicle {vehicle} {notice.message}"
        self.located |= self.fleet.located
        law = self.observer.step(self.fleet, t)
        for ev in law.events:
            self.journal.core_event(ev)
        if t - self._last_states >= self.mission.simulation.output_interval:
            self._last_states = t
            leader = self.ids[law.leader] if law.leader >= 0 else None
            self.journal.log.states(t, self.ids, self.fleet.pos, self.fleet.vel, leader)

    async def _monitor(self) -> None:
        """Snapshots to the viewers and log flushing, off the control loop (as fly's)."""
        while True:
            if self.options.viewers:
                self._publish()
            if self.log is not None:
                self.log.flush()
            await asyncio.sleep(1.0 / SNAPSHOT_RATE)

    def _publish(self) -> SwarmSnapshot:
        now = self.clock.now()
        snap = self.observer.snapshot(
            self.fleet,
            now,
            self.phase,
            message=self.journal.message,
            drops=unplaced(self.fleet, now, self.link_timeout),
        )
        for viewer in self.options.viewers:
            viewer.snapshot(snap)
        return snap

    def _outcome(self, reason: str, last: SwarmSnapshot) -> WatchOutcome:
        heard = self.notices.ever_heard
        result = self.journal.result
        return WatchOutcome(
            reason=reason,
            t_end=self.clock.now(),
            heard=[self.ids[i] for i in np.flatnonzero(heard)],
            not_heard=[self.ids[i] for i in np.flatnonzero(~heard)],
            unlocated=[self.ids[i] for i in np.flatnonzero(heard & ~self.located)],
            events=dict(self.count.counts),
            leader_changes=result.leader_changes,
            formation_reached_at=result.formation_reached_at,
            last=last,
            log_dir=self.log.directory if self.log is not None else None,
        )
