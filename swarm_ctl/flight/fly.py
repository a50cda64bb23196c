"""``swarm-ctl fly`` and ``check``: wire a mission to its vehicles, fly it (or only check
it), and write the log.

This is the composition root: it picks the links (the mission's, or the bundled stub's
on loopback), builds the clock, the :class:`~swarm_ctl.mavlink.swarm.Swarm`, the flight log and
the live view, installs the Ctrl-C/SIGTERM handlers that turn a signal into an orderly
abort, runs :class:`~swarm_ctl.flight.sequence.Flight`, and finally writes metrics and plots
and the verdict (:mod:`swarm_ctl.flight.outcome`). Before it starts a simulator it makes
sure nothing already talks on the simulator's ports (:mod:`swarm_ctl.flight.port_probe`).
:func:`check` runs the same pre-flight check on a read-only swarm and stops there.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import json
from collections.abc import AsyncIterator, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from swarm_ctl.clock import VehicleClock
from swarm_ctl.control import Controller
from swarm_ctl.flight import check as preflight_check
from swarm_ctl.flight import legs
from swarm_ctl.flight.embedded_stub import EmbeddedStub, StubOptions, wiring_for
from swarm_ctl.flight.journal import FlightResult
from swarm_ctl.flight.operator import OperatorChannel
from swarm_ctl.flight.outcome import Outcome, judge
from swarm_ctl.flight.port_probe import ensure_quiet
from swarm_ctl.flight.px4_sitl import Px4Error, Px4Sitl, find_bundle, px4_links
from swarm_ctl.flight.relay import EventRelay
from swarm_ctl.flight.sequence import Flight
from swarm_ctl.flight.signals import stop_on_signals, unless_stopped
from swarm_ctl.flight.timebase import Expected
from swarm_ctl.mavlink.links import SITL_BASE_PORT, Link, default_link, parse_link
from swarm_ctl.mavlink.signing import SigningKey
from swarm_ctl.mavlink.swarm import Swarm
from swarm_ctl.mission import Mission
from swarm_ctl.record.flight_log import FlightLog
from swarm_ctl.record.metrics import compute_metrics
from swarm_ctl.record.plots import plot_alpha, plot_trajectories
from swarm_ctl.record.trajectory import read_trajectory
from swarm_ctl.view.terminal import TerminalView
from swarm_ctl.view.viewer import Viewer, running


@dataclass
class FlyOptions:
    """Command-line choices for one flight."""

    log_dir: Path
    #: the bundled stub's or PX4 SITL's speed (default 1); with the mission's links, the
    #: clock rate the vehicles must be measured at (default: whatever they agree on)
    sitl_speed: float | None = None
    base_port: int = 14540
    stub_args: list[str] = field(default_factory=list)
    #: what flies the mission. None: the mission decides (its links are real vehicles;
    #: no links, the bundled stub). "stub": the bundled stub, also for a mission whose
    #: links it can serve (udpin on this machine: one shared port, base + i, or PX4
    #: SITL's ports; see embedded_stub.wiring_for). "px4": real PX4 SITL, no links.
    sitl: Literal["stub", "px4"] | None = None
    #: the PX4 SITL bundle folder (else $SWARM_CTL_PX4_BUNDLE), for ``sitl="px4"``
    px4_bundle: Path | None = None
    live: bool = True
    #: plug-ins fed every snapshot and event (the dashboard, MQTT), after the terminal
    #: view if any; started before the links open, stopped after the log is written
    viewers: Sequence[Viewer] = ()
    #: where a viewer's operator commands (hold, land, RTL, abort all) reach the flight
    operator: OperatorChannel | None = None
    #: where viewers' own events (e.g. the MQTT broker lost) reach the flight log
    relay: EventRelay | None = None
    #: MAVLink 2 signing (``--signing-key-file`` or the mission's security section):
    #: every link signs and hears only what is signed; the bundled stub gets the key file
    signing_key: SigningKey | None = None


@dataclass
class FlyOutcome:
    """What ``fly`` reports back: the flight result, metrics, stub ground truth, verdict."""

    result: FlightResult
    metrics: dict[str, Any]
    stub_report: dict[str, Any] | None
    log_dir: Path
    verdict: Outcome


def _links(mission: Mission, base_port: int) -> list[Link]:
    given = mission.links()
    if all(url is not None for url in given):
        return [parse_link(url) for url in given if url is not None]
    return [default_link(i, base_port) for i in range(mission.vehicles.n)]


@contextlib.asynccontextmanager
async def _vehicles(
    mission: Mission, opts: FlyOptions, px4: Px4Sitl | None
) -> AsyncIterator[tuple[list[Link], EmbeddedStub | Px4Sitl | None]]:
    """The mission's links, PX4 SITL's, or the bundled stub's at ``sitl_speed``; the
    second is the simulator we started, if any."""
    named = mission.links()[0] is not None
    if named and opts.sitl != "stub":
        yield _links(mission, opts.base_port), None
        return
    if px4 is not None:
        async with px4:
            yield px4_links(mission), px4
        return
    links = _links(mission, opts.base_port)
    stub = EmbeddedStub(mission, opts.log_dir, _stub_options(mission, opts))
    async with stub:
        yield links, stub


def _expected(mission: Mission, opts: FlyOptions) -> Expected | None:
    """The rate the vehicles' clocks must show (the flight checks it before arming):
    ``--sitl-speed``'s, else the simulator's we start (1), else none (the mission's
    links: whatever rate the vehicles agree on)."""
    if opts.sitl_speed is not None:
        return Expected(opts.sitl_speed, f"--sitl-speed {opts.sitl_speed:g}")
    if mission.links()[0] is not None and opts.sitl != "stub":
        return None
    return Expected(1.0, "--sitl-speed 1 (the default)")


def _stub_options(mission: Mission, opts: FlyOptions) -> StubOptions:
    """How to run the bundled stub; for a mission with links (``--sitl stub``), wired
    to them, or StubError saying why the stub cannot serve them."""
    key_file = opts.signing_key.path if opts.signing_key is not None else None
    options = StubOptions(
        speed=opts.sitl_speed or 1.0,
        base_port=opts.base_port,
        seed=mission.simulation.seed,  # the stub's noise and wind draw from it
        extra_args=opts.stub_args,
        signing_key_file=key_file,
    )
    if mission.links()[0] is None:
        return options
    return wiring_for(_links(mission, opts.base_port), options)


def _simulator_links(mission: Mission, opts: FlyOptions, px4: Px4Sitl | None) -> list[Link]:
    """The links of a simulator we start (none for real vehicles: theirs answer; with
    ``--sitl stub`` the mission's own links are the stub's)."""
    if mission.links()[0] is not None and opts.sitl != "stub":
        return []
    return px4_links(mission) if px4 is not None else _links(mission, opts.base_port)


def _swarm(
    mission: Mission, links: list[Link], opts: FlyOptions, log: FlightLog, expected: Expected | None
) -> Swarm:
    """The mission's swarm on ``links``, its clock starting at the rate expected (it moves
    to the one measured), every packet tapped into the log; the same for fly and check."""
    clock = VehicleClock(expected.rate if expected is not None else 1.0)
    swarm = Swarm(
        mission.vehicle_ids(),
        mission.system_ids(),
        links,
        (mission.home.lat, mission.home.lon, mission.home.alt),
        clock,
        mission.flight.control_rate,
        tap=log.mavlink,
        key=opts.signing_key,
        max_speed=mission.limits.max_speed,
    )
    for leg in mission.route:  # targets followed on a link: listened to, never flown
        if leg.follow is not None:
            swarm.follow(parse_link(leg.follow.link), leg.follow.system_id)
    return swarm


def _px4(mission: Mission, opts: FlyOptions) -> Px4Sitl | None:
    """PX4 SITL for the mission, if asked for and the mission names no links; checked
    before anything starts. Real time only, on PX4's own fixed ports."""
    if opts.sitl != "px4":
        return None
    if mission.links()[0] is not None:
        raise Px4Error("--sitl px4 starts PX4 SITL for a mission that names no links")
    if opts.base_port != SITL_BASE_PORT:
        raise Px4Error(f"PX4 SITL's ports are fixed: --base-port must be {SITL_BASE_PORT}")
    if opts.stub_args:
        raise Px4Error("--sitl-arg is the bundled stub's fault injection: not with --sitl px4")
    if opts.signing_key is not None:
        raise Px4Error(
            "--sitl px4 does not install a signing key in PX4 SITL: fly it without one, or "
            "install the key in PX4 yourself and give the mission its links"
        )
    return Px4Sitl(mission, opts.log_dir, find_bundle(opts.px4_bundle), opts.sitl_speed or 1.0)


async def fly(mission: Mission, mission_path: Path, opts: FlyOptions) -> FlyOutcome:
    """Fly ``mission``; never raises for vehicle trouble (that is in the result).
    Raises :class:`Px4Error` or :class:`StubError` before anything starts for an
    impossible PX4 SITL or stub choice, :class:`PortsInUse` when something already talks
    on the simulator's ports."""
    stop = asyncio.Event()
    ids = mission.vehicle_ids()
    px4 = _px4(mission, opts)
    if opts.sitl == "stub":
        _stub_options(mission, opts)  # a mission's links the stub cannot serve: say so now
    # Load (on a machine's first run: compile, ~15 s) the control kernels before any
    # link or stub exists: done later, the compile would hold the interpreter while
    # the vehicles' telemetry piles up unread (see Controller.warm_up). Meanwhile, a
    # simulator we are about to start must find its ports quiet (PortsInUse).
    await asyncio.gather(
        asyncio.to_thread(Controller(mission.control_params).warm_up),
        ensure_quiet(_simulator_links(mission, opts, px4)),
    )
    viewers: list[Viewer] = [TerminalView()] if opts.live else []
    viewers += opts.viewers
    stub: EmbeddedStub | None = None
    async with running(viewers):
        with stop_on_signals(stop), _frozen_heap(), FlightLog(opts.log_dir, mission_path) as log:
            async with _vehicles(mission, opts, px4) as (links, sim):
                stub = sim if isinstance(sim, EmbeddedStub) else None
                expected = _expected(mission, opts)
                swarm = _swarm(mission, links, opts, log, expected)
                await swarm.open()
                try:
                    flight = Flight(mission, swarm, log, viewers, stop, expected)
                    if sim is not None:
                        sim.watch(flight.simulator_died)
                    if opts.operator is not None:
                        opts.operator.target = flight
                    if opts.relay is not None:
                        opts.relay.bind(flight.journal)
                    result = await flight.run()
                finally:
                    if opts.relay is not None:
                        opts.relay.bind(None)
                    await swarm.close()
            report = stub.report() if stub else None
            verdict = judge(result, report, dict(zip(mission.system_ids(), ids, strict=True)))
            flight.journal.event("outcome", **verdict.as_dict())  # log and viewers, t now
            metrics = _finish_log(log, mission, result, report, viewers, verdict)
    return FlyOutcome(result, metrics, report, opts.log_dir, verdict)


@dataclass
class CheckOutcome:
    """What ``check`` reports back: the verdicts, the stub's ground truth, the log."""

    report: preflight_check.CheckReport
    stub_report: dict[str, Any] | None
    log_dir: Path


#: The check's verdicts, beside its tlog in the log directory.
CHECK_FILE = "check.json"


async def check(mission: Mission, mission_path: Path, opts: FlyOptions) -> CheckOutcome:
    """The pre-flight check of ``mission`` on the vehicles ``fly`` would fly (the same
    links, stub or PX4 SITL from ``opts``; its viewers and live view are not used).

    The swarm is opened read-only (GCS heartbeat, parameter reads, message requests):
    nothing that arms, changes a mode, streams a setpoint or sets a parameter can leave.
    Raises :class:`Px4Error` before anything starts for an impossible PX4 SITL choice,
    :class:`Stopped` on Ctrl-C or SIGTERM (the stub or PX4 stopped in order first).
    """
    px4 = _px4(mission, opts)
    stub: EmbeddedStub | None = None
    stop = asyncio.Event()
    with stop_on_signals(stop), FlightLog(opts.log_dir, mission_path) as log:
        async with _vehicles(mission, opts, px4) as (links, sim):
            stub = sim if isinstance(sim, EmbeddedStub) else None
            # the check runs on the expected clock
            swarm = _swarm(mission, links, opts, log, _expected(mission, opts))
            await swarm.open(passive=True, reads=True)
            try:
                report = await unless_stopped(preflight_check.run(swarm, mission), stop)
                for fields in report.events():
                    log.event("preflight", swarm.clock.now(), **fields)
            finally:
                await swarm.close()
        stub_report = stub.report() if stub else None
    text = json.dumps(report.as_json(), indent=2, ensure_ascii=False)
    (opts.log_dir / CHECK_FILE).write_text(text + "\n", encoding="utf-8")
    return CheckOutcome(report, stub_report, opts.log_dir)


@contextlib.contextmanager
def _frozen_heap() -> Iterator[None]:
    """Keep the cyclic garbage collector's full passes short while vehicles fly.

    A full (generation 2) pass walks every object the process holds: numba, llvmlite,
    pydantic and numpy make that 150-170 ms measured in a long-lived process, three
    missed control ticks at 20 Hz and, against a sped-up stub, past PX4's offboard
    timeout. Everything alive at take-off lives for the whole flight anyway, so it is
    moved out of the collector's sight (``gc.freeze``) and given back afterwards.
    """
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def _finish_log(
    log: FlightLog,
    mission: Mission,
    result: FlightResult,
    report: dict[str, Any] | None,
    viewers: Sequence[Viewer],
    verdict: Outcome,
) -> dict[str, Any]:
    """metrics.json and plots from the recorded trajectory, as ``simulate`` writes them;
    the formation figures count only the vehicles still in the formation."""
    log.flush()
    metrics: dict[str, Any] = {
        "mission": mission.name,
        "ok": verdict.ok,
        "outcome": verdict.as_dict(),
        "completed": result.ok,
        "phase": str(result.phase),
        "reason": result.reason,
        "arrived": result.arrived,
        "formed": result.formed,
        "drops": [{"vehicle": d.vehicle_id, "t": d.t, "reason": d.reason} for d in result.drops],
        "end_states": {str(v): state for v, state in result.end_states.items()},
        "separation_breaches": result.separation_breaches,
        "late_ticks": result.late_ticks,
        "worst_tick_lag": result.worst_tick_lag,
        "formation_error_active": result.final_formation_error,
    }
    if report is not None:
        metrics["stub_collisions"] = report.get("collisions", [])
    for viewer in viewers:  # what a viewer counted (MQTT drops, dashboard frames)
        key = getattr(viewer, "metrics_key", None)
        if key is not None:
            metrics[key] = viewer.stats()  # type: ignore[attr-defined]
    path = log.directory / "trajectory.csv"
    if path.exists():
        params = mission.control_params
        traj = read_trajectory(path)
        dropped = {d.vehicle_id: d.t for d in result.drops}  # the trajectory's clock
        starts = [leg["t_start"] for leg in result.legs]
        trace = legs.route_trace(legs.plans(mission), starts, traj.t, result.followed)
        metrics.update(
            compute_metrics(
                traj,
                params,
                mission.safety_radius,
                result.core_events,
                dropped,
                legs=result.legs,
                route=trace,
            )
        )
        plot_trajectories(
            traj,
            params,
            log.directory / "trajectories.png",
            events=result.core_events,
            title=f"{mission.name} (flown)",
            route=trace,
        )
        plot_alpha(
            traj,
            params,
            log.directory / "alpha.png",
            events=result.core_events,
            title=f"{mission.name} (flown): α(t)",
            route=trace,
        )
    (log.directory / "metrics.json").write_text(json.dumps(metrics, indent=2, default=str) + "\n")
    return metrics
