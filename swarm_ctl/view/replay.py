"""Replay: a finished flight's log played back to the viewers, with seek, pause and speed.

Folding. The recorded packets go through the telemetry reducer the flight used
(:meth:`FleetState.apply`, in file order, at their log time), so every position lands
in the mission frame exactly as the controller saw it. The mission's law is stepped on
that telemetry by an observer (:class:`~swarm_ctl.view.observe.FormationObserver`)
where the flight's own control ticks were, i.e.
before each batch of setpoints it sent while it steered (phases ``formation`` and
``hold``), damping on the setpoints recorded before it: each vehicle's last
SET_POSITION_TARGET_LOCAL_NED turned back into the mission frame, which is what the
flight's law damped on (measured velocity where none is fresh). Time base:
:mod:`swarm_ctl.view.replay_log`.

Seeking. Every ``checkpoint_every`` log seconds a copy of the fold's state is kept
(FleetState, the observer, the setpoints), and while playing an indexer folds the
whole log beside play to make them: a seek restarts from the last checkpoint before
its target (unless folding on from where play is costs less) and emits none of the
snapshots in between.

Events. Each event of ``events.jsonl`` goes to every viewer once when play reaches its
``t``, in file order. A seek sends ``event("seek", t, {"from": old_t})`` and then the
backlog, every event up to the new time again: a viewer that clears its event list on
``seek`` always holds exactly the log's events up to now.
"""

from __future__ import annotations

import asyncio
import bisect
import contextlib
import copy
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from swarm_ctl.control.target import TargetState
from swarm_ctl.mavlink.fleet import FleetState, FloatArray, IntArray
from swarm_ctl.mission import Mission
from swarm_ctl.view.observe import FormationObserver
from swarm_ctl.view.replay_log import LogEvent, ReplayError, ReplayLog, read_log
from swarm_ctl.view.route_log import RouteLog
from swarm_ctl.view.snapshot import SwarmSnapshot
from swarm_ctl.view.viewer import Viewer

__all__ = ["Checkpoints", "LogFold", "Replay", "ReplayError", "ReplayLog", "read_log"]

#: Phases in which the flight's law steered, so the observer steps and its terms show.
STEERING = ("formation", "hold")
#: A setpoint older than this many control periods is no longer being flown.
SETPOINT_PERIODS = 5


class LawObserver(Protocol):
    """What replay needs of the mission's law on observed telemetry (FormationObserver).

    Its state must be replaced at each step, never mutated, so a shallow copy of it is
    a checkpoint.
    """

    def step(
        self,
        fleet: FleetState,
        now: float,
        damping: FloatArray | None = None,
        target: TargetState | None = None,
    ) -> Any:
        """One step of the law at ``now`` toward ``target`` (None: the leg's fixed one)."""
        ...

    @property
    def leg(self) -> int:
        """The leg the law flies."""
        ...

    def begin_leg(
        self, leg: int, fleet: FleetState, now: float, target: TargetState | None = None
    ) -> None:
        """Fly leg ``leg`` from ``now`` on."""
        ...

    def snapshot(
        self,
        fleet: FleetState,
        now: float,
        phase: str,
        message: str = "",
        v_cmd: FloatArray | None = None,
        drops: Mapping[int, str] | None = None,
    ) -> SwarmSnapshot:
        """The swarm now, with the law's last step."""
        ...


#: Builds the observer for a mission and its vehicle ids (``FormationObserver`` itself).
ObserverFactory = Callable[[Mission, Sequence[int]], LawObserver]


@dataclass
class _State:
    """The log folded up to ``t``: what a checkpoint copies."""

    fleet: FleetState
    observer: LawObserver
    setpoint: FloatArray  # (N, 3) each vehicle's last velocity setpoint, local NED
    setpoint_t: FloatArray  # (N,) its log time
    packet: int  # next entry of ReplayLog.folded
    step: int  # next observer step
    t: float

    def copy(self) -> _State:
        return replace(
            self,
            fleet=copy.deepcopy(self.fleet),
            observer=copy.copy(self.observer),
            setpoint=self.setpoint.copy(),
            setpoint_t=self.setpoint_t.copy(),
        )


class Checkpoints:
    """Copies of a fold's state every ``every`` log seconds, shared by the folds of a log
    (the player's and its indexer's): a seek folds at most ``every`` seconds of log."""

    def __init__(self, every: float = 5.0) -> None:
        if not every > 0:
            raise ValueError(f"checkpoint interval must be positive, not {every}")
        self.every = every
        self.times: list[float] = []
        self.states: list[_State] = []

    def add(self, t: float, state: _State) -> None:
        """Keep a copy of ``state`` (at log time ``t``) unless one that late is kept."""
        if not self.times or t > self.times[-1]:
            self.times.append(t)
            self.states.append(state.copy())

    def before(self, t: float) -> tuple[float, _State]:
        """The latest checkpoint at or before ``t`` (copy its state to fold on)."""
        k = bisect.bisect_right(self.times, t) - 1
        return self.times[k], self.states[k]


class Phases:
    """The flight's phase at any log time, from the ``phase`` events (``connect`` first)."""

    def __init__(self, events: Sequence[LogEvent]) -> None:
        phases = [e for e in events if e.kind == "phase"]
        self.t = np.maximum.accumulate([e.t for e in phases] or [-math.inf])
        self.names = [str(e.fields.get("phase")) for e in phases]

    def at(self, t: FloatArray) -> list[str]:
        """The phase in force at each of the times ``t``."""
        k = np.searchsorted(self.t, t, side="right") - 1
        return [self.names[i] if i >= 0 else "connect" for i in np.atleast_1d(k).tolist()]


def law_ticks(log: ReplayLog, phases: Phases) -> IntArray:
    """Positions in ``log.folded`` where the law steps: the flight's control ticks (their
    batches of setpoints) while it steered.

    A tick writes its phase change before it computes and sends its batch (the tick that
    enters the formation already steps the law; landing starts after the last tick), so
    a batch was computed by the law when the phase in force as it went out steers.
    """
    if not len(log.ticks):
        return np.empty(0, dtype=np.int64)
    steering = np.array([phase in STEERING for phase in phases.at(log.t[log.ticks])], bool)
    ticks: IntArray = log.ticks[steering]
    return ticks


def mission_frame(fleet: FleetState, v_ned: FloatArray) -> FloatArray:
    """(N, 2) east/north of local-NED vectors: the inverse of :meth:`FleetState.to_local`
    (the turn by each vehicle's convergence angle that :attr:`FleetState.vel` makes)."""
    cos_g, sin_g = np.cos(fleet.convergence), np.sin(fleet.convergence)
    vn, ve = v_ned[:, 0], v_ned[:, 1]
    return np.column_stack((vn * sin_g + ve * cos_g, vn * cos_g - ve * sin_g))


def event_message(event: LogEvent) -> str | None:
    """The status line an event leaves, as the flight's journal words it (None: none)."""
    f = event.fields
    if event.kind == "phase":
        return f"phase {f.get('phase')}"
    if event.kind == "leader_change":
        return f"leader {f.get('old')} → {f.get('new')} ({f.get('reason')})"
    if event.kind == "drop":
        return f"vehicle {f.get('vehicle')} dropped: {f.get('reason')}"
    if event.kind in ("refusal", "info", "error", "abort", "operator"):
        return str(f.get("message") or f.get("reason") or f.get("action") or event.kind)
    return None


class LogFold:
    """The log folded up to a log time, moved with :meth:`move`; no clock, no viewers."""

    def __init__(
        self, log: ReplayLog, observer: ObserverFactory, checkpoints: Checkpoints | None = None
    ) -> None:
        mission = log.mission
        self.log = log
        self.mission = mission
        self.vehicle_ids = mission.vehicle_ids()
        self.dt = 1.0 / mission.flight.control_rate
        self.checkpoints = checkpoints or Checkpoints()
        self.phases = Phases(log.events)
        self.route = RouteLog(mission, log.events)
        self.steps = law_ticks(log, self.phases).tolist()
        self._rows = log.rows.tolist()
        self._t = log.t.tolist()
        self._packets = log.folded.tolist()
        self._setpoint = log.setpoint.tolist()
        self._due = np.maximum.accumulate([e.t for e in log.events] or [0.0])
        n = len(self.vehicle_ids)
        home = (mission.home.lat, mission.home.lon, mission.home.alt)
        fleet = FleetState(np.array(mission.system_ids(), dtype=np.int64), home)
        fleet.bound_speed(mission.limits.max_speed)  # the flight's own plausibility bound
        self.state = _State(
            fleet, observer(mission, self.vehicle_ids), np.zeros((n, 3)), np.full(n, -math.inf),
            packet=0, step=0, t=-math.inf,
        )  # fmt: skip
        self.checkpoints.add(-math.inf, self.state)
        self.packets_folded = 0  # counted: what a seek costs
        self.move(0.0)

    @property
    def t(self) -> float:
        return self.state.t

    def move(self, t: float) -> None:
        """Fold to log time ``t``: on from here, or from the last checkpoint before it
        when that is behind ``t`` and not behind here (backwards, or far ahead)."""
        mark, kept = self.checkpoints.before(t)
        if t < self.state.t or mark > self.state.t:
            self.state = kept.copy()
        every = self.checkpoints.every
        k = math.floor(max(self.state.t, 0.0) / every) + 1
        while k * every <= t:
            self._fold(k * every)
            self.checkpoints.add(k * every, self.state)
            k += 1
        self._fold(t)

    def _fold(self, t: float) -> None:
        """Packets up to ``t``, the law stepped before each tick's batch among them."""
        state, steps = self.state, self.steps
        end = bisect.bisect_right(self._t, t, lo=state.packet)
        while state.step < len(steps) and steps[state.step] < end:
            at = steps[state.step]
            self._packets_to(at)
            now = self._t[at]
            target, leg = self.route.law_target(now), self.route.leg_at(now)
            if leg != state.observer.leg:  # the flight began the next leg here
                state.observer.begin_leg(leg, state.fleet, now, target)
            state.observer.step(state.fleet, now, self._damping(now), target)
            state.step += 1
        self._packets_to(end)
        state.t = t

    def _packets_to(self, end: int) -> None:
        """Fold the packets before position ``end``."""
        state, times, rows = self.state, self._t, self._rows
        for j in range(state.packet, end):
            if self._setpoint[j]:
                state.setpoint[rows[j]] = self.log.velocity[j]
                state.setpoint_t[rows[j]] = times[j]
                continue
            msg = self.log.tlog.decode(self._packets[j])
            if msg is not None:
                state.fleet.apply(rows[j], msg, times[j])
        self.packets_folded += end - state.packet
        state.packet = end

    def _fresh(self, t: float) -> np.ndarray[Any, np.dtype[np.bool_]]:
        return np.asarray(t - self.state.setpoint_t <= SETPOINT_PERIODS * self.dt)

    def setpoints(self, t: float) -> FloatArray:
        """(N, 2) the setpoints being flown at ``t``, mission frame (0 where none)."""
        fresh = self._fresh(t)
        return np.where(fresh[:, None], mission_frame(self.state.fleet, self.state.setpoint), 0.0)

    def _damping(self, t: float) -> FloatArray:
        measured = np.nan_to_num(self.state.fleet.vel)
        return np.where(self._fresh(t)[:, None], self.setpoints(t), measured)

    def events_due(self, t: float) -> int:
        """How many events (in file order) play has reached at ``t``."""
        return int(np.searchsorted(self._due, t, side="right")) if self.log.events else 0

    def snapshot(self) -> SwarmSnapshot:
        """The swarm at the fold's time, as the flight's viewers saw it."""
        t, events = self.t, self.log.events[: self.events_due(self.t)]
        (phase,) = self.phases.at(np.array(t))
        messages = [m for m in map(event_message, events) if m is not None]
        index = {v: i for i, v in enumerate(self.vehicle_ids)}
        drops = {
            index[e.fields["vehicle"]]: str(e.fields.get("reason", ""))
            for e in events
            if e.kind == "drop" and e.fields.get("vehicle") in index
        }
        snap = self.state.observer.snapshot(
            self.state.fleet, t, phase, messages[-1] if messages else "", self.setpoints(t), drops
        )
        snap = self._target_now(snap, t)
        if phase in STEERING:
            return snap
        # outside formation the flight shows the law's leader and errors, not its terms
        return replace(snap, nodes=(), vehicles=tuple(replace(v, forces={}) for v in snap.vehicles))

    def _target_now(self, snap: SwarmSnapshot, t: float) -> SwarmSnapshot:
        """``snap`` with the leg flown at ``t`` and its target then (not at the law's
        last step: between steps, and outside the formation, the target moves on)."""
        target, leg = self.route.target_at(t), self.route.leg_at(t)
        if target is None:  # a followed target never reported
            position, velocity = (math.nan, math.nan), (0.0, 0.0)
        else:
            (x, y), (vx, vy) = target.position.tolist(), target.velocity.tolist()
            position, velocity = (x, y), (vx, vy)
        lead = next((v for v in snap.vehicles if v.vehicle_id == snap.leader_vehicle_id), None)
        dist = math.nan if lead is None else math.hypot(lead.x - position[0], lead.y - position[1])
        return replace(
            snap,
            target=position,
            target_velocity=velocity,
            leg=leg,
            legs=self.route.count,
            distance_to_target=dist,
        )


class PlayClock(Protocol):
    """Wall time for the player; tests give a simulated one."""

    def now(self) -> float:
        """Seconds, monotonic."""
        ...

    async def wait(self, seconds: float, wake: asyncio.Event) -> None:
        """Return after ``seconds`` (inf: never) or as soon as ``wake`` is set."""
        ...


class WallClock:
    """The real monotonic clock."""

    def now(self) -> float:
        return time.monotonic()

    async def wait(self, seconds: float, wake: asyncio.Event) -> None:
        timeout = None if math.isinf(seconds) else max(0.0, seconds)
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(wake.wait(), timeout)


class Replay:
    """A flight log played on a clock to viewers; the control object of the dashboard.

    :meth:`run` plays; :meth:`seek`, :meth:`set_speed`, :meth:`pause`, :meth:`resume`,
    :meth:`state` and :meth:`stop` may be called at any time (from a viewer too).
    Snapshots come every ``1/snapshot_rate`` s of log time, or more log time apart when
    that would exceed ``max_wall_rate`` a wall second (fast play); a player that falls
    behind skips ahead instead of bursting.
    """

    def __init__(
        self,
        log: ReplayLog,
        observer: ObserverFactory,
        *,
        checkpoint_every: float = 5.0,
        snapshot_rate: float = 15.0,
        max_wall_rate: float = 60.0,
        clock: PlayClock | None = None,
    ) -> None:
        self.log = log
        self.observer = observer
        self.fold = LogFold(log, observer, Checkpoints(checkpoint_every))
        self.snapshot_rate = snapshot_rate
        self.max_wall_rate = max_wall_rate
        self.speed = 1.0
        self.paused = False
        self._clock: PlayClock = clock or WallClock()
        self._wake = asyncio.Event()
        self._anchor = (self._clock.now(), 0.0)  # (wall, log time) play is measured from
        self._seek_from: float | None = None
        self._delivered = 0  # events handed to the viewers
        self._stopped = False

    @classmethod
    def open(
        cls, directory: str | Path, observer: ObserverFactory = FormationObserver, **options: Any
    ) -> Replay:
        """The replay of the log in ``directory``; :class:`ReplayError` if there is none."""
        return cls(read_log(directory), observer, **options)

    @property
    def duration(self) -> float:
        return self.log.duration

    # -- control ------------------------------------------------------------------------

    def state(self) -> dict[str, Any]:
        """Where play is: ``t_s`` and ``duration_s`` (log s), ``speed``, ``paused``."""
        return {
            "t_s": self.fold.t,
            "duration_s": self.duration,
            "speed": self.speed,
            "paused": self.paused,
        }

    def seek(self, t_s: float) -> None:
        """Go to log time ``t_s`` (clamped to the log); the next snapshot is there."""
        if not math.isfinite(t_s):
            raise ValueError(f"cannot seek to {t_s}")
        if self._seek_from is None:
            self._seek_from = self.fold.t
        self.fold.move(min(max(float(t_s), 0.0), self.duration))
        self._reanchor(self.fold.t)

    def set_speed(self, speed: float) -> None:
        """Play ``speed`` log seconds per wall second from now on."""
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be a positive number, not {speed}")
        self._reanchor(self._log_now())
        self.speed = float(speed)

    def pause(self) -> None:
        """Hold play at the last snapshot's time: no snapshot until a seek or resume."""
        self.paused = True
        self._reanchor(self.fold.t)

    def resume(self) -> None:
        """Play on from where play is."""
        self.paused = False
        self._reanchor(self.fold.t)

    def stop(self) -> None:
        """End :meth:`run` at once (the viewer closed, Ctrl-C)."""
        self._stopped = True
        self._wake.set()

    def _log_now(self) -> float:
        """Log time play has reached by the wall clock (not yet folded)."""
        wall, t = self._anchor
        if self.paused:
            return self.fold.t
        return max(min(t + (self._clock.now() - wall) * self.speed, self.duration), self.fold.t)

    def _reanchor(self, t: float) -> None:
        """Measure play from log time ``t`` now (every control call) and wake the player."""
        self._anchor = (self._clock.now(), t)
        self._wake.set()

    # -- playing ------------------------------------------------------------------------

    def snapshot(self) -> SwarmSnapshot:
        """The swarm at the current log time."""
        return self.fold.snapshot()

    async def run(
        self, viewers: Sequence[Viewer], speed: float = 1.0, *, hold_at_end: bool = False
    ) -> None:
        """Start the viewers, play to the end of the log, stop them.

        With ``hold_at_end`` play pauses at the end instead of returning and waits for
        a seek (or :meth:`stop`): what a dashboard wants.
        """
        self._wake = asyncio.Event()  # of this run's event loop
        self._seek_from, self._delivered = None, 0  # a seek before play is where it starts
        self._stopped = False
        self.set_speed(speed)
        self._reanchor(self.fold.t)
        for viewer in viewers:
            await viewer.start()
        indexer = asyncio.create_task(self._index(), name="replay-index")
        try:
            await self._play(viewers, hold_at_end)
        finally:
            indexer.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await indexer
            for viewer in viewers:
                with contextlib.suppress(Exception):  # one viewer's trouble stops no other
                    await viewer.stop()

    async def _index(self) -> None:
        """Fold the whole log once beside play, one checkpoint interval per turn of the
        event loop, so that a seek anywhere soon costs one interval at most."""
        ahead = LogFold(self.log, self.observer, self.fold.checkpoints)
        while ahead.t < self.duration:
            ahead.move(min(ahead.t + ahead.checkpoints.every, self.duration))
            await asyncio.sleep(0)

    async def _play(self, viewers: Sequence[Viewer], hold_at_end: bool) -> None:
        self._emit(viewers)
        while not self._stopped:
            self._wake.clear()
            if self._seek_from is not None:
                self._emit_seek(viewers)
            elif self.fold.t >= self.duration and not self.paused:
                if not hold_at_end:
                    return
                self.pause()
            elif self.paused:
                await self._clock.wait(math.inf, self._wake)
            else:
                await self._tick(viewers)

    async def _tick(self, viewers: Sequence[Viewer]) -> None:
        """Wait for the next snapshot's time, fold to it, emit; a control call cuts in."""
        period = max(1.0 / self.snapshot_rate, self.speed / self.max_wall_rate)
        target = min(self.fold.t + period, self.duration)
        wall, t0 = self._anchor
        await self._clock.wait(wall + (target - t0) / self.speed - self._clock.now(), self._wake)
        if self._wake.is_set():
            return  # re-plan with the new state
        behind = self._log_now()
        if behind - target > period:
            target = behind
        self.fold.move(target)
        self._emit(viewers)

    def _emit(self, viewers: Sequence[Viewer]) -> None:
        """Every event play has reached that was not sent yet, then a snapshot."""
        due = self.fold.events_due(self.fold.t)
        for event in self.log.events[self._delivered : due]:
            for viewer in viewers:
                viewer.event(event.kind, event.t, dict(event.fields))
        self._delivered = max(self._delivered, due)
        snapshot = self.fold.snapshot()
        for viewer in viewers:
            viewer.snapshot(snapshot)

    def _emit_seek(self, viewers: Sequence[Viewer]) -> None:
        """After a seek: the ``seek`` event, the backlog up to now, a snapshot."""
        for viewer in viewers:
            viewer.event("seek", self.fold.t, {"from": self._seek_from})
        self._seek_from = None
        self._delivered = 0
        self._emit(viewers)
