"""The flight sequence of ``swarm-ctl fly``: pre-flight → climb → formation → hold → land,
with formation → hold once per leg of the mission (:mod:`swarm_ctl.flight.legs`).

One control task drives every airborne phase at the mission's control rate: each tick
reads the telemetry once, runs the supervisor, then the formation tick (or a position
hold while climbing) and publishes the setpoints. Any abort ends the same way: every
vehicle still flying is sent to the mission's abort action and we wait for it.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import Sequence

import numpy as np

from swarm_ctl.clock import Ticker
from swarm_ctl.control.target import TargetState
from swarm_ctl.flight import actions, bringup, check, outcome, timebase
from swarm_ctl.flight.journal import FlightLogLike, FlightResult, Journal, Phase
from swarm_ctl.flight.legs import Route, plans
from swarm_ctl.flight.operator import OPERATOR_ACTIONS
from swarm_ctl.flight.predict import stop_point
from swarm_ctl.flight.signals import Stopped, unless_stopped
from swarm_ctl.flight.tick import FormationTick, TickResult, altitude_rate, climbed, position_hold
from swarm_ctl.mavlink.fleet import BoolArray, FloatArray
from swarm_ctl.mavlink.links import parse_link
from swarm_ctl.mavlink.swarm import Swarm
from swarm_ctl.mavlink.target_source import FollowedTarget
from swarm_ctl.mission import Mission
from swarm_ctl.safety import envelope, supervisor
from swarm_ctl.view.snapshot import SwarmSnapshot, vehicle_views
from swarm_ctl.view.viewer import Viewer

__all__ = ["Abort", "Flight", "FlightResult", "Phase", "PreflightError"]

#: Phases in which the control law steers the swarm (so its terms mean something).
CONTROLLED = (Phase.FORMATION, Phase.HOLD)


#: How often viewers get a snapshot (wall clock): the dashboard's 10 updates a second.
SNAPSHOT_RATE = 15.0


class Abort(Exception):
    """Stop the mission and send every flying vehicle to ``action`` (default: the
    mission's abort action)."""

    def __init__(self, reason: str, action: str | None = None) -> None:
        super().__init__(reason)
        self.action = action


class PreflightError(Exception):
    """The mission cannot start; nothing has taken off."""


class Flight:
    """One mission flown over ``swarm``; :meth:`run` returns a :class:`FlightResult`."""

    def __init__(
        self,
        mission: Mission,
        swarm: Swarm,
        log: FlightLogLike,
        viewers: Sequence[Viewer] = (),
        stop: asyncio.Event | None = None,
        expected_rate: timebase.Expected | None = None,
    ) -> None:
        self.mission = mission
        self.expected_rate = expected_rate  # a clock rate the operator named
        self.settings = mission.flight
        self.swarm = swarm
        self.fleet = swarm.fleet
        self.clock = swarm.clock
        self.log = log
        self.viewers = viewers
        self.stop = stop or asyncio.Event()
        self.journal = Journal(log, self.clock, swarm.vehicle_ids, viewers)
        self.result = self.journal.result
        self.params = mission.control_params
        self.dt = 1.0 / self.settings.control_rate
        self.envelope = envelope.Envelope.from_mission(mission)
        self.route = Route(plans(mission), self.settings.formation_timeout)
        #: leg → the followed target's source (legs with ``follow``)
        self.sources: dict[int, FollowedTarget] = {
            k: swarm.follow(parse_link(leg.follow.link), leg.follow.system_id)
            for k, leg in enumerate(mission.route)
            if leg.follow is not None
        }
        self.target_lost = False  # the followed target's source is silent: holding
        self.route_started = False  # the first leg began (its target moves from then on)
        self.tick = FormationTick(
            self.params, self.envelope, self.dt, lead=self.settings.response_time
        )
        self.interventions = envelope.InterventionMonitor(swarm.vehicle_ids)
        n = self.fleet.n
        self.ready = np.zeros(n, bool)  # passed pre-flight
        self.logged = np.zeros(n, bool)  # took off: the trajectory's vehicles
        self.active = np.zeros(n, bool)  # in the formation
        self.flying = np.zeros(n, bool)  # armed by us and not yet handed off
        self.armed_by_us = np.zeros(n, bool)  # ever: whose end state the outcome judges
        self.separation = outcome.SeparationRecord(swarm.vehicle_ids, mission.safety_radius)
        self.v_cmd = np.zeros((n, 2))  # the setpoints sent last
        self.vz_cmd = np.zeros(n)
        self.hold_xy = np.zeros((n, 2))
        self.alt_sp = mission.altitudes()
        self.phase = Phase.CONNECT
        self.last: TickResult | None = None  # the last formation tick
        self.t_start = 0.0
        self._last_states = -math.inf
        self._side_tasks: set[asyncio.Task[None]] = set()  # commands to dropped vehicles
        self._operator: str | None = None  # an operator's command, acted on next tick
        self._failure: str | None = None  # something outside failed (the simulator died)
        self._resets_seen = np.zeros(0)  # estimator resets already journaled, per vehicle

    # -- the sequence ---------------------------------------------------------------------

    async def run(self) -> FlightResult:
        monitor = asyncio.create_task(self._monitor(), name="monitor")
        follower: asyncio.Task[None] | None = None
        try:
            await self._preflight()
            follower = asyncio.create_task(self._follow_clock(), name="clock-follower")
            await self._arm()
            await self._airborne()
            await self._finish(self.settings.end_action)
            self.result.ok = True
            self._set_phase(Phase.DONE)
        except PreflightError as exc:
            self.result.reason = str(exc)
            self.journal.event("error", message=str(exc))
            await self._abort_flying(str(exc))
        except Abort as exc:
            await self._abort_flying(str(exc), exc.action)
        except asyncio.CancelledError:
            await self._abort_flying("cancelled")
            raise
        except Exception as exc:  # a bug must still leave the vehicles safe
            await self._abort_flying(f"internal error: {exc!r}")
            raise
        finally:
            for task in (monitor, follower):
                if task is not None:
                    task.cancel()
                    with contextlib.suppress(asyncio.CancelledError):
                        await task
            self.result.phase = self.phase
            self.result.t_end = self.clock.now()
            self._record_end()
            self._publish_snapshot()
            self.log.flush()
        return self.result

    def _record_end(self) -> None:
        """Who took off, and the state the telemetry leaves every vehicle we armed in."""
        ids = self.swarm.vehicle_ids
        self.result.took_off = [int(ids[i]) for i in np.flatnonzero(self.logged)]
        heard = self.fleet.link_ok(self.clock.now(), self.settings.link_timeout)
        self.result.end_states = outcome.end_states(ids, self.armed_by_us, self.fleet.armed, heard)
        self.result.separation_breaches = self.separation.breaches

    def _set_phase(self, phase: Phase, **fields: object) -> None:
        self.phase = phase
        self.journal.phase(phase, **fields)

    def _check_stop(self) -> None:
        if self._failure is not None:
            raise Abort(self._failure)
        if self._operator is not None:
            raise Abort(f"operator: {self._operator} all", OPERATOR_ACTIONS[self._operator])
        if self.stop.is_set():
            raise Abort("stopped by operator (signal)")

    def simulator_died(self, reason: str, abort: bool = True) -> None:
        """The simulator flying the vehicles is gone: say so, and (``abort``: the one
        process that flew them all, the stub) end the flight at its next tick rather than
        wait for every vehicle to fall silent. One PX4 instance is one vehicle: that one
        is dropped as silent and the others fly on."""
        died = self.result.simulator_died
        self.result.simulator_died = f"{died}; {reason}" if died else reason
        self.journal.event("error", message=reason)
        self.journal.message = reason
        if abort and self._failure is None:
            self._failure = reason

    def operator(self, action: str) -> str:
        """An operator's command to the whole swarm (hold, land, rtl or abort all): the
        flight ends with it at its next tick. Returns what will happen, or raises
        ValueError when it cannot be done now."""
        if action not in OPERATOR_ACTIONS:
            raise ValueError(
                f"unknown action {action!r}, expected one of {sorted(OPERATOR_ACTIONS)}"
            )
        if self.phase in (Phase.LAND, Phase.DONE, Phase.ABORT) or self._operator is not None:
            raise ValueError(f"the mission is already ending (phase {self.phase})")
        self._operator = action
        then = OPERATOR_ACTIONS[action] or self.settings.abort_action
        self.journal.event("operator", action=action, then=then)
        return f"{action} all: every flying vehicle goes to {then}"

    async def _preflight(self) -> None:
        """The pre-flight check (:mod:`swarm_ctl.flight.check`), stream rates and the
        mission's PX4 parameters on the vehicles it found ready, then their clock rate.

        A wrong or duplicate system id, or clocks that cannot share one time base, is a
        configuration error and stops the mission before anything arms. A vehicle the
        check finds not ready is left on the ground (``refusal``) and the mission goes on
        if ``min_vehicles`` are ready; with fewer it stops there (``result.not_ready``),
        nothing armed. The parameters ``fly`` sets are set after the check, so a value
        still to be set never refuses a vehicle.
        """
        self._set_phase(Phase.CONNECT)
        # the kernels must be loaded before the 20 Hz loop needs them (``fly`` did it
        # before opening any link, so this is one step unless driven some other way)
        await asyncio.to_thread(self.tick.controller.warm_up)
        # the check can wait twice connect_timeout for a vehicle: Ctrl-C ends it at once
        try:
            report = await unless_stopped(check.run(self.swarm, self.mission), self.stop)
        except Stopped as exc:
            raise Abort(str(exc)) from None
        self.result.preflight = report
        self._check_stop()  # an operator's command from a viewer
        self._log_check(report)
        wiring = report.problems + report.wiring
        if wiring:
            for problem in wiring:
                self.journal.event("refusal", message=problem)
            self.result.not_ready = True
            raise PreflightError("; ".join(wiring))
        failures: dict[int, BaseException] = {
            i: bringup.BringUpError(v.vehicle_id, f"not ready: {v.reason}")
            for i, v in enumerate(report.verdicts)
            if not v.ready
        }
        self._exclude(failures)
        self.ready = np.array([v.ready for v in report.verdicts])
        try:
            self._require(int(self.ready.sum()), "ready", failures)
        except PreflightError:
            self.result.not_ready = True
            raise
        ready = [int(i) for i in np.flatnonzero(self.ready)]
        configured = await actions.gather_rows(ready, self._configure)
        self._exclude(configured)
        self.ready[list(configured)] = False
        self._require(int(self.ready.sum()), "ready", failures | configured)
        await self._time_base(failures | configured)

    async def _time_base(self, failures: dict[int, BaseException]) -> None:
        """Measure the ready vehicles' clock rate and run the clock at it (or refuse)."""
        rows = [int(i) for i in np.flatnonzero(self.ready)]
        rates = await timebase.measure(self.fleet.stamps, rows)
        usable = timebase.timed(rates)
        untimed: dict[int, BaseException] = {
            i: bringup.BringUpError(
                self.swarm.vehicle_ids[i],
                f"too few LOCAL_POSITION_NED to time its clock ({int(rates.samples[i])} "
                f"over {rates.span[i]:.1f} s, {timebase.MIN_SAMPLES} over "
                f"{timebase.MIN_SPAN:g} s needed)",
            )
            for i in rows
            if not usable[i]
        }
        self._exclude(untimed)
        failures |= untimed
        self.ready[list(untimed)] = False
        self._require(int(self.ready.sum()), "ready", failures)
        timed = np.flatnonzero(self.ready)
        ids = [self.swarm.vehicle_ids[i] for i in timed]
        try:
            window = float(np.median(rates.span[timed]))
            base = timebase.settle(
                rates.rate[timed], rates.sigma[timed], ids, self.expected_rate, window
            )
        except timebase.ClockError as exc:
            self.journal.event("refusal", message=str(exc))
            raise PreflightError(str(exc)) from None
        previous = self.clock.speed
        self.clock.set_speed(base.speed)
        self.journal.event("clock_rate", **base.fields(), previous=previous, reason="bring-up")
        self.journal.message = f"the vehicles' clock runs at {timebase.rate_text(base.speed)}"
        await self._await_first_target()

    async def _await_first_target(self) -> None:
        """A first leg that follows a target needs its position before anything arms:
        up to ``connect_timeout`` for the first report, else the mission stops here."""
        source = self.sources.get(0)
        if source is None:
            return
        follow = self.mission.route[0].follow
        assert follow is not None
        timeout = self.settings.connect_timeout
        try:
            await unless_stopped(asyncio.wait_for(source.first.wait(), timeout), self.stop)
        except Stopped as exc:
            raise Abort(str(exc)) from None
        except TimeoutError:
            message = (
                f"target: no position from system {follow.system_id} on {follow.link} "
                f"within connect_timeout {timeout:g} s (GLOBAL_POSITION_INT or "
                "LOCAL_POSITION_NED)"
            )
            self.journal.event("refusal", message=message)
            raise PreflightError(message) from None
        self.journal.event("target_found", system_id=follow.system_id, link=follow.link)

    async def _follow_clock(self) -> None:
        """Keep the clock on the vehicles' rate in flight (see :class:`timebase.Follower`)."""
        follower = timebase.Follower(self.clock, self.fleet.stamps, self.swarm.vehicle_ids)
        while True:
            await asyncio.sleep(timebase.FOLLOW_PERIOD)  # a measuring cadence: wall time
            for kind, fields in follower.check(time.monotonic(), self.ready):
                self.journal.event(kind, **fields)
                self.journal.message = fields.get("message") or (
                    f"the vehicles' clock now runs at {timebase.rate_text(fields['speed'])}"
                )

    def _log_check(self, report: check.CheckReport) -> None:
        """Every verdict to the log; what will change (and lags) to the operator too."""
        for fields in report.events():
            self.journal.event("preflight", **fields)
            for note in fields["notes"]:
                self.journal.message = f"vehicle {fields['vehicle']}: {note}"

    async def _configure(self, i: int) -> None:
        """Stream rates and the mission's PX4 parameters on vehicle row ``i``."""
        await bringup.request_rates(self.swarm, i, self.settings.telemetry_rates)
        await bringup.apply_params(self.swarm, i, self.settings.px4_params)

    def _note(self, message: str) -> None:
        """What bring-up did about a command it could not confirm, for the log."""
        self.journal.event("info", message=message)
        self.journal.message = message

    def _exclude(self, failures: dict[int, BaseException]) -> None:
        for i, exc in failures.items():
            self.journal.refusal(i, exc, left_on_ground=True)

    def _require(self, n_ok: int, what: str, failures: dict[int, BaseException]) -> None:
        self._check_stop()
        needed = self.settings.min_vehicles
        if n_ok < needed:
            why = "; ".join(str(e) for e in failures.values())
            raise PreflightError(
                f"only {n_ok} of {self.fleet.n} vehicles {what}, mission needs {needed}: {why}"
            )

    async def _arm(self) -> None:
        self._set_phase(Phase.ARM)
        # every vehicle into OFFBOARD first, then every one armed: PX4 disarms one that
        # has not taken off COM_DISARM_PRFLT after arming, so the slow part (a lossy
        # link's retries) must not lie between the first ARM and the climb
        rows = [int(i) for i in np.flatnonzero(self.ready)]
        failures = await actions.gather_rows(rows, self._offboard_row)
        rows = [i for i in rows if i not in failures]
        failures |= await actions.gather_rows(rows, self._arm_row)
        failures |= await self._rearm_auto_disarmed()
        self._exclude(failures)
        self._require(int(self.flying.sum()), "armed", failures)
        self.active = self.flying.copy()
        self.logged = self.flying.copy()
        self.hold_xy = self.fleet.pos.copy()
        self.v_cmd[:] = 0.0

    async def _offboard_row(self, i: int) -> None:
        await bringup.enter_offboard(self.swarm, i, self._note)

    async def _arm_row(self, i: int) -> None:
        try:
            await bringup.arm(self.swarm, i, self._note)
        except bringup.BringUpError as exc:
            if exc.armed:  # it armed and could not be disarmed: ours to land
                self.armed_by_us[i] = True
            raise
        self.flying[i] = self.armed_by_us[i] = True

    async def _rearm_auto_disarmed(self) -> dict[int, BaseException]:
        """PX4 disarms a vehicle that has not taken off within COM_DISARM_PRFLT of arming
        (commander's auto-disarm, 10 s by default): while a lossy link's retries kept
        another vehicle's ARM going, the first ones can be disarmed on the ground again.
        Arm those once more (the others are already counting); one still disarmed stays
        on the ground, never counted as flying, nor as fallen when the climb starts."""
        down = [int(i) for i in np.flatnonzero(self.flying & ~self.fleet.armed)]
        for i in down:
            self.flying[i] = self.armed_by_us[i] = False
            self._note(f"vehicle {self.swarm.vehicle_ids[i]}: disarmed by PX4 on the ground "
                       "before the climb (COM_DISARM_PRFLT): arming it again")  # fmt: skip
        if not down:
            return {}
        failures = await actions.gather_rows(down, self._offboard_row)
        rows = [i for i in down if i not in failures]
        return failures | await actions.gather_rows(rows, self._arm_row)

    # -- airborne phases ------------------------------------------------------------------

    async def _airborne(self) -> None:
        """Climb, then fly the formation to each leg's target and hold there."""
        self._set_phase(Phase.CLIMB)
        self.t_start = self.clock.now()
        ticker = Ticker(self.clock, self.dt)
        while True:
            t = await ticker.wait()
            self._check_stop()
            self._supervise(t)
            pos, alt = self.fleet.pos, self.fleet.alt  # the telemetry, read once per tick
            if self.phase is Phase.CLIMB:
                if not climbed(self.alt_sp, alt, self.active):
                    self._climb_tick(pos, alt)
                else:  # the formation's first tick is this one: no phase without a law
                    self.route.start(t)
                    self.route_started = True
                    self.result.legs = self.route.summary()
                    self._set_phase(Phase.FORMATION, leg=0)
                    self.v_cmd = np.where(self.active[:, None], self.fleet.vel, 0.0)
            if self.phase is not Phase.CLIMB:
                live = self._live_target(t, pos)
                if self.target_lost:
                    self._hold_tick(t, pos, alt)
                    self.route.pause(self.dt)
                else:
                    self._formation_tick(t, pos, alt, self.dt, live)
                    if self._leg_step(t, pos, live):
                        return
            if t - self.t_start > self.settings.timeout:
                raise Abort(f"flight timeout after {self.settings.timeout:g} s")
            self.result.late_ticks = ticker.late
            self.result.worst_tick_lag = ticker.worst_lag

    def _live_target(self, t: float, pos: FloatArray) -> TargetState | None:
        """The followed target now (legs with ``follow``); a source silent for
        link_timeout is lost: an event, and the swarm holds its position until it is
        heard again (an event too), then the formation goes on."""
        source = self.sources.get(self.route.index)
        if source is None:
            return None
        live = source.state(t, self.settings.link_timeout)
        follow = self.mission.route[self.route.index].follow
        assert follow is not None
        where = {"system_id": follow.system_id, "link": follow.link, "leg": self.route.index}
        if live is None and not self.target_lost:
            self.target_lost = True
            self.hold_xy = pos.copy()
            self.journal.event("target_lost", **where, silent_for=round(t - source.heard, 2))
            self.journal.message = f"target {follow.system_id} lost: holding position"
        elif live is not None and self.target_lost:
            self.target_lost = False
            self.v_cmd = np.where(self.active[:, None], self.fleet.vel, 0.0)
            self.journal.event("target_found", **where)
            self.journal.message = f"target {follow.system_id} found again: formation"
        return live

    def _hold_tick(self, t: float, pos: FloatArray, alt: FloatArray) -> None:
        """Position hold where the swarm was when its target was lost (as in the climb);
        the trajectory goes on being logged."""
        v, vz = position_hold(self.hold_xy, pos), self._altitude_rate(alt)
        out = envelope.apply(self.envelope, pos, alt, v, vz, self.v_cmd, self.vz_cmd, self.dt)
        self._send(out)
        if t - self._last_states >= self.mission.simulation.output_interval:
            self._last_states = t
            self._log_states(t, pos, self.last.law.leader if self.last is not None else -1)

    def _leg_step(self, t: float, pos: FloatArray, live: TargetState | None = None) -> bool:
        """The route's verdict on this tick (:class:`~swarm_ctl.flight.legs.Route`): the
        leader at the leg's target, the hold begun, the next leg begun; True when the
        last leg's hold is over."""
        assert self.last is not None
        law, route = self.last.law, self.route
        lead_pos = pos[law.leader] if law.leader >= 0 else None
        formed = self.tick.memory.formed  # the core's FormationReached (hysteresis inside)
        change = route.update(t, law, lead_pos, formed, live)
        leg = route.index
        if change is not None:
            self.result.legs = route.summary()
        if change == "reached":
            self.result.arrived = True
            self.journal.event("info", message="leader reached the target", leg=leg)
        elif change == "hold":
            self._set_phase(Phase.HOLD, formed=formed, leg=leg)
        elif change in ("next", "done"):
            done = route.records[-1 if change == "done" else -2]
            self.journal.event("leg", **done.fields())
            if change == "done":
                return True
            self.result.arrived = self.result.formed = False  # judged at the last leg
            plan = route.leg
            active = self.active
            for ev in self.tick.begin_leg(
                plan.params, t, pos, active, plan.keep_leader, self._next_target(t)
            ):
                self.journal.core_event(ev)
            self.params = plan.params
            self._set_phase(Phase.FORMATION, leg=leg)
        return False

    def _supervise(self, t: float) -> None:
        drops = supervisor.check(
            self.fleet, self.active, t, self.settings.link_timeout, self.swarm.vehicle_ids
        )
        for drop in drops:
            self.active[drop.index] = False
            # PX4 or a pilot has it now (never fight them), unless we must land it ourselves
            self.flying[drop.index] = bool(drop.action)
            row = np.zeros(self.fleet.n, bool)
            row[drop.index] = True
            self.swarm.stop_streaming(row)
            self.journal.drop(drop)
            if drop.action:
                task = asyncio.create_task(self._command_all(row, drop.action))
                self._side_tasks.add(task)
                task.add_done_callback(self._side_tasks.discard)
        n = int(self.active.sum())
        if n < self.settings.min_vehicles:
            raise Abort(
                f"{n} vehicles left in the formation, mission needs {self.settings.min_vehicles}"
            )

    def _climb_tick(self, pos: FloatArray, alt: FloatArray) -> None:
        v, vz = position_hold(self.hold_xy, pos), self._altitude_rate(alt)
        out = envelope.apply(self.envelope, pos, alt, v, vz, self.v_cmd, self.vz_cmd, self.dt)
        self._send(out)

    def _altitude_rate(self, alt: FloatArray) -> FloatArray:
        return altitude_rate(self.alt_sp, alt, self.settings.max_climb)

    def _last_report(self, t: float) -> TargetState | None:
        """The flown leg's followed target as last reported (None: not followed, or not
        heard yet)."""
        source = self.sources.get(self.route.index)
        if source is None or not source.first.is_set():
            return None
        return source.state(t, math.inf)

    def _next_target(self, t: float) -> TargetState | None:
        """The new leg's target where it is now (a followed one: its last report)."""
        if self.route.index in self.sources:
            return self._last_report(t)
        return self.route.target(t)

    def _formation_tick(
        self, t: float, pos: FloatArray, alt: FloatArray, dt: float,
        live: TargetState | None = None,
    ) -> None:  # fmt: skip
        vz = self._altitude_rate(alt)
        vel, delay = self.fleet.vel, self._delay(t)
        silent = ~self.fleet.link_ok(t, self.settings.link_timeout) & ~self.active
        if silent.any():  # lost: an obstacle where it will have stopped, not a ghost
            pos, vel = pos.copy(), vel.copy()
            pos[silent] = stop_point(pos[silent], vel[silent], self.params.max_accel)
            vel[silent] = 0.0
        tick = self.tick.step(
            t, pos, alt, self.v_cmd, vz, self.vz_cmd, self.active, vel, delay=delay,
            target=self.route.target(t, live),
            # a reset is judged between fresh samples, on the vehicle's own clock (a
            # bunch of late datagrams read at once is no jump)
            sample_time=self.fleet.boot_s,
        )  # fmt: skip
        assert tick.envelope is not None  # the flight always has one
        self._send(tick.envelope)
        self.last = tick
        if self.phase is Phase.HOLD and self.tick.memory.formed:
            self.result.formed = True  # held at the target
        self.result.final_formation_error = tick.law.formation_error
        for ev in tick.law.events:
            self.journal.core_event(ev)
        self._note_resets()
        if t - self._last_states >= self.mission.simulation.output_interval:
            self._last_states = t
            self._log_states(t, pos, tick.law.leader)
            if live is not None:  # a followed target: where it was, for the log's figures
                x, y = (round(float(c), 3) for c in live.position)
                self.result.followed.append((t, x, y))
                self.journal.write("target", t, x=x, y=y, leg=self.route.index)

    def _note_resets(self) -> None:
        """An ``estimator_reset`` event for each position jump the controller's estimate
        re-anchored this period (swarm_ctl/control/estimator.py)."""
        found = self.tick.estimate.resets
        seen = self._resets_seen
        if found.shape != seen.shape:
            seen = np.zeros_like(found)
        for i in np.flatnonzero(found > seen).tolist():
            jump = float(np.hypot(*self.tick.estimate.offset[i]))
            self.journal.event(
                "estimator_reset", vehicle=self.swarm.vehicle_ids[i], jump=round(jump, 2)
            )
        self._resets_seen = found.copy()

    def _delay(self, now: float) -> FloatArray:
        """How late each vehicle's state is by the time our setpoint reaches it: the age
        of its position sample plus the link's round trip (the sample left the vehicle
        half a trip before it arrived; our setpoint lands half a trip after we send
        it), each capped at link_timeout."""
        cap = self.settings.link_timeout
        age = np.clip(now - self.fleet.local_heard, 0.0, cap)
        rtt = np.clip(np.nan_to_num(self.fleet.rtt, nan=0.0), 0.0, cap)
        return age + rtt

    def _send(self, out: envelope.EnvelopeResult) -> None:
        self.v_cmd = np.where(self.active[:, None], out.v, 0.0)
        self.vz_cmd = np.where(self.active, out.vz, 0.0)
        self.swarm.publish(self.v_cmd, self.vz_cmd, self.active)
        t = self.clock.now()
        self.journal.envelope(t, self.interventions.update(t, out))
        heard = self.fleet.link_ok(t, self.settings.link_timeout)
        self.separation.update(t, out.interventions, heard)

    def _log_states(self, t: float, pos: FloatArray, leader: int) -> None:
        """One trajectory sample of every vehicle that took off; a silent one's position
        is unknown (NaN), not its last report frozen in place."""
        rows = self.logged
        leader_vehicle_id = self.swarm.vehicle_ids[leader] if leader >= 0 else None
        vehicle_ids = [self.swarm.vehicle_ids[i] for i in np.flatnonzero(rows)]
        stale = ~self.fleet.link_ok(t, self.settings.link_timeout)[rows]
        p, v = pos[rows], self.fleet.vel[rows]
        if stale.any():
            p, v = p.copy(), v.copy()
            p[stale] = v[stale] = np.nan
        self.log.states(t, vehicle_ids, p, v, leader_vehicle_id)

    # -- the end ------------------------------------------------------------------------

    async def _finish(self, action: str) -> None:
        self.journal.envelope(self.clock.now(), self.interventions.close(self.clock.now()))
        self._set_phase(Phase.LAND, action=action)
        await self._command_all(self.flying, action)
        await self._wait_landed(self.flying, 180.0)

    async def _command_all(self, rows: BoolArray, action: str) -> None:
        """Send ``action`` to ``rows``; refusals go to the log."""
        for i, exc in (await actions.command_all(self.swarm, rows, action)).items():
            self.journal.refusal(i, exc)

    async def _wait_landed(self, rows: BoolArray, timeout: float) -> None:
        if not await actions.wait_landed(self.swarm, rows, timeout):
            self.journal.event("error", message="vehicles still armed")

    async def _abort_flying(self, reason: str, action: str | None = None) -> None:
        self._set_phase(Phase.ABORT, reason=reason)
        self.result.reason = reason
        action = action or self.settings.abort_action
        self.journal.event("abort", reason=reason, action=action)
        self.log.flush()
        rows = self.flying.copy()
        if not rows.any():
            return
        with contextlib.suppress(Exception):
            await self._command_all(rows, action)
            if action == "hold":
                await actions.wait_mode(self.swarm, rows, "AUTO.LOITER", 10.0)
            else:
                await self._wait_landed(rows, 180.0 if action == "land" else 600.0)

    # -- what people see ----------------------------------------------------------------

    async def _monitor(self) -> None:
        """Snapshots to the viewers, unknown system ids and log flushing, off the
        setpoint path."""
        while True:
            self.journal.strangers(self.swarm.stranger_reports())
            self.journal.security(self.swarm.security_reports())
            self._publish_snapshot()
            self.log.flush()
            await asyncio.sleep(1.0 / SNAPSHOT_RATE)

    def _target_now(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Where the flown leg's target is now and how fast it moves, for the viewers
        (a followed one: its last report; not heard yet: unknown, NaN)."""
        now = self.clock.now()
        live = self._last_report(now)
        if live is None and self.route.index in self.sources:  # not heard yet
            return (math.nan, math.nan), (0.0, 0.0)
        state = self.route.target(now, live)
        if state is None:  # a fixed target
            return self.route.leg.params.target, (0.0, 0.0)
        if not self.route_started and live is None:  # it waits where it starts
            return self.route.leg.params.target, (0.0, 0.0)
        (x, y), (vx, vy) = state.position.tolist(), state.velocity.tolist()
        return (x, y), (vx, vy)

    def _publish_snapshot(self) -> None:
        if self.viewers:
            snapshot = self.snapshot()
            for viewer in self.viewers:
                viewer.snapshot(snapshot)

    def snapshot(self) -> SwarmSnapshot:
        """The swarm now, for the terminal, MQTT and the dashboard."""
        target, target_velocity = self._target_now()
        return vehicle_views(
            self.fleet,
            self.swarm.vehicle_ids,
            now=self.clock.now(),
            link_timeout=self.settings.link_timeout,
            phase=str(self.phase),
            law=self.last.law if self.last is not None else None,
            target=target,
            drops={d.index: d.reason for d in self.result.drops},
            message=self.journal.message,
            v_cmd=self.v_cmd,
            steering=self.phase in CONTROLLED,
            target_velocity=target_velocity,
            leg=self.route.index,
            legs=len(self.route.legs),
        )
