"""Track a moving target in ``simulate`` and write the table of docs/moving-target.md.

The default mission's swarm (missions/line_formation.yaml: five drones, a 10 m row,
max_speed 8 m/s, max_accel 4 m/s²) follows a target moving at 1, 3 and 5 m/s on a
straight line (``velocity``: east, along the approach direction, and north, across
it) and on a circle of radius 80 m (a ``track`` of waypoints
every 2°), simulated with the bundled stub's velocity lag (τ = 0.25 s) for 240 s. Every
figure is read from the run's own record (``metrics.json``'s ``legs`` and the
trajectory judged against the target as it moved).

Usage: ``python benchmarks/tracking_table.py [--out docs/moving-target.md]`` (about a
minute; without ``--out`` it prints the rows).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from swarm_ctl.mission import Mission
from swarm_ctl.record.metrics import alpha_series, compute_metrics, formation_error_series
from swarm_ctl.sim import route_trace, simulate_mission, to_trajectory

ROOT = Path(__file__).resolve().parents[1]
BASE = ROOT / "missions" / "line_formation.yaml"
SPEEDS = (1.0, 3.0, 5.0)
PATHS = ("line east", "line north", "circle")
DURATION = 240.0
RADIUS = 80.0
CENTRE = (200.0, 60.0)
STUB_LAG = 0.25

#: tracking = from this long after the hold began (the leader is at r^τ then, settling)
SETTLE = 20.0

HEADER = (
    "| path | speed (m/s) | reached (s) | held from (s) | α at reach (°) "
    "| max \\|α\\| approaching (°) | formation error tracking, max / RMS (m) "
    "| leader to target tracking, max (m) | closest pair (m) | collisions |"
)


def _target(path: str, speed: float) -> dict[str, Any]:
    if path == "line east":  # along the approach direction β_d = 0°
        return {"position": [100.0, 60.0], "velocity": [speed, 0.0]}
    if path == "line north":  # across it
        return {"position": [150.0, 20.0], "velocity": [0.0, speed]}
    omega = speed / RADIUS
    angles = np.arange(0.0, omega * DURATION + math.radians(2.0), math.radians(2.0))
    track = [
        {"t": float(a / omega), "position": [CENTRE[0] + RADIUS * math.cos(a),
                                             CENTRE[1] + RADIUS * math.sin(a)]}
        for a in angles
    ]  # fmt: skip
    return {"track": track}


def mission(path: str, speed: float) -> Mission:
    """The default mission chasing a target on ``path`` at ``speed``, held all along."""
    data = yaml.safe_load(BASE.read_text())
    data["target"] = {
        **_target(path, speed),
        "approach_angle": data["target"]["approach_angle"],
        "reach_radius": data["target"]["reach_radius"],
    }
    data["flight"]["hold_time"] = DURATION
    data["simulation"]["duration"] = DURATION
    return Mission.model_validate(data)


def row(path: str, speed: float) -> dict[str, Any]:
    """One run's figures: approaching = the leader 1 to 3 r^τ from the moving target
    before it reached it; tracking = from :data:`SETTLE` s after the hold began (the
    formation reached with the leader within r^τ of the target) to the end."""
    m = mission(path, speed)
    result = simulate_mission(m, lag=STUB_LAG)
    traj = to_trajectory(result, m.vehicle_ids())
    trace = route_trace(result)
    metrics = compute_metrics(traj, result.params, m.safety_radius, result.events,
                              legs=result.legs, route=trace)  # fmt: skip
    (leg,) = metrics["legs"]
    tracking = traj.t >= leg["time_to_hold"] + SETTLE
    err = formation_error_series(traj, result.params, route=trace)[tracking]
    lead = traj.pos[np.arange(traj.t.size), traj.leader]
    dist = np.hypot(*(lead - result.target).T)
    r = m.route[0].reach_radius
    approaching = (traj.t < leg["time_to_target"]) & (dist >= r) & (dist <= 3 * r)
    alpha = np.degrees(alpha_series(traj, result.params, trace))[approaching]
    dist = dist[tracking]
    return {
        "path": path,
        "speed": speed,
        "reached": leg["time_to_target"],
        "formed": leg["time_to_hold"],
        "alpha_reach": leg["alpha_at_reach_deg"],
        "alpha_max": float(np.nanmax(np.abs(alpha))),
        "err_max": float(err.max()),
        "err_rms": float(np.sqrt(np.mean(err**2))),
        "dist_max": float(dist.max()),
        "closest": metrics["min_pairwise_distance"],
        "collisions": metrics["collisions"]["total"],
    }


def line(r: dict[str, Any]) -> str:
    return (
        f"| {r['path']} | {r['speed']:g} | {r['reached']:.1f} | {r['formed']:.1f} "
        f"| {r['alpha_reach']:.2f} | {r['alpha_max']:.1f} | {r['err_max']:.2f} / "
        f"{r['err_rms']:.2f} | {r['dist_max']:.2f} | {r['closest']:.2f} | {r['collisions']} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    rows = [line(row(path, v)) for path in PATHS for v in SPEEDS]
    text = "\n".join([HEADER, "|" + "---|" * 10, *rows])
    if args.out is None:
        print(text)
        return
    doc = args.out.read_text(encoding="utf-8")
    start, end = "<!-- tracking-table -->", "<!-- /tracking-table -->"
    head, rest = doc.split(start)
    _, tail = rest.split(end)
    args.out.write_text(f"{head}{start}\n{text}\n{end}{tail}", encoding="utf-8")


if __name__ == "__main__":
    main()
