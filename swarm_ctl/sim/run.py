"""Run a mission file through the fast simulator and write its outputs.

:func:`run_simulation` is what ``swarm-ctl simulate MISSION --out DIR`` calls. It writes

- ``DIR/trajectory.csv`` — ``t,id,x,y,vx,vy,leader`` every output interval;
- ``DIR/metrics.json`` — :func:`swarm_ctl.record.metrics.compute_metrics` plus run facts;
- ``DIR/trajectories.png`` and ``DIR/alpha.png`` — the paper-style figures;
- ``DIR/events.json`` — every event the core reported (leader changes, formation).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from swarm_ctl.flight.legs import plans
from swarm_ctl.mission import Mission
from swarm_ctl.record.metrics import RouteTrace, compute_metrics
from swarm_ctl.record.plots import plot_alpha, plot_trajectories
from swarm_ctl.record.trajectory import Trajectory, TrajectoryWriter
from swarm_ctl.safety.envelope import Envelope
from swarm_ctl.sim.engine import ProgressCallback, SimResult, simulate
from swarm_ctl.sim.environment import SimEnvironment


def to_trajectory(result: SimResult, ids: list[int]) -> Trajectory:
    """The simulator's record as the trajectory arrays metrics and plots read."""
    return Trajectory(
        t=result.t,
        ids=np.asarray(ids, dtype=np.int64),
        pos=result.pos,
        vel=result.vel,
        leader=result.leader,
    )


def route_trace(result: SimResult) -> RouteTrace | None:
    """The simulated run's legs and target per sample (None: one fixed target, judged
    against ``params.target`` as the paper's figures are)."""
    if len(result.leg_params) <= 1 and bool(np.all(result.target == result.params.target)):
        return None
    return RouteTrace(result.leg, result.target, result.leg_params)


def simulate_mission(
    mission: Mission,
    *,
    lag: float | None = None,
    progress: ProgressCallback | None = None,
) -> SimResult:
    """Simulate a mission with its own settings (``lag`` overrides the file's), in its
    ``simulation`` noise, estimator resets and wind. ValueError for a mission that
    follows a live target: there is none here."""
    if any(leg.follow is not None for leg in mission.route):
        raise ValueError("simulate cannot follow a live target (target.follow)")
    sim = mission.simulation
    start = mission.start_positions()
    return simulate(
        mission.control_params,
        start,
        sim.duration,
        sim.dt,
        output_interval=sim.output_interval,
        lag=sim.lag if lag is None else lag,
        envelope=Envelope.from_mission(mission),
        altitudes=mission.altitudes(),
        progress=progress,
        legs=plans(mission),
        formation_timeout=mission.flight.formation_timeout,
        environment=SimEnvironment.from_settings(len(start), sim),
    )


def run_simulation(mission: Mission, out_dir: str | Path, progress: bool = True) -> dict[str, Any]:
    """Simulate ``mission``, write CSV, metrics, events and plots to ``out_dir``.

    Returns the metrics dictionary (also written to ``metrics.json``). With
    ``progress`` a rich progress bar shows simulated time.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    result = _with_progress_bar(mission) if progress else simulate_mission(mission)
    wall = time.perf_counter() - start
    ids = mission.vehicle_ids()
    traj = to_trajectory(result, ids)
    with TrajectoryWriter(out / "trajectory.csv", ids) as writer:
        writer.write_block(traj.t, traj.pos, traj.vel, traj.leader)
    params = result.params
    trace = route_trace(result)
    metrics = compute_metrics(
        traj, params, mission.safety_radius, result.events, legs=result.legs, route=trace
    )
    metrics["mission"] = mission.name
    metrics["dt"] = result.dt
    metrics["wall_time_s"] = round(wall, 4)
    metrics["realtime_factor"] = round(metrics["duration"] / wall, 1) if wall > 0 else None
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    events = [{"type": type(e).__name__, **asdict(e)} for e in result.events]
    (out / "events.json").write_text(json.dumps(events, indent=2) + "\n", encoding="utf-8")
    plot_trajectories(
        traj, params, out / "trajectories.png", events=result.events, title=mission.name,
        route=trace,
    )  # fmt: skip
    plot_alpha(
        traj, params, out / "alpha.png", events=result.events, title=f"{mission.name}: α(t)",
        route=trace,
    )  # fmt: skip
    return metrics


def _with_progress_bar(mission: Mission) -> SimResult:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    columns = (
        TextColumn("[bold]simulating[/] {task.description}"),
        BarColumn(),
        TextColumn("{task.completed:.0f}/{task.total:.0f} s simulated"),
        TimeElapsedColumn(),
    )
    with Progress(*columns, transient=False) as bar:
        task = bar.add_task(mission.name, total=mission.simulation.duration)

        def update(t: float, _total: float) -> None:
            bar.update(task, completed=t)

        return simulate_mission(mission, progress=update)
