"""Formation error during a 60 s hold at the target, in estimator noise with and without
wind: line_formation and the paper's Fig. 6, simulated and (``--stub``) flown.

Each mission runs in four worlds: still and exact; estimator noise (0.3 m / 0.1 m/s
Gauss-Markov, the models' defaults); noise and a 5 m/s wind toward 60° with 1 m/s gusts;
and the same plus an estimator reset (2 m) every 60 s per vehicle. The vehicles lag
their setpoints by τ = 0.25 s in all of them (the stub's; wind needs a lag).

The hold starts when the leader is inside the reach radius and the formation has been
reached, and lasts 60 s. The error is ``swarm_ctl.record.metrics.formation_error_series``
(the farthest node from its nearest vehicle, nodes placed from the leader): in
``simulate`` of the true positions, and also the law's own error on what it is told;
flown, of the positions the controller logged (telemetry: the vehicles' estimates), over
the flight's 60 s ``hold`` phase.

Usage: ``python benchmarks/noise_table.py [--stub] [--seed N]`` (simulate: about 20 s;
``--stub`` flies each mission in each world, at ``--speed`` (default 6x), a few minutes;
on a loaded machine an accelerated flight can lose its links, which the table then says).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from swarm_ctl.control import FormationReached
from swarm_ctl.mission import EkfResets, Mission, Noise, Wind, load_mission
from swarm_ctl.record.metrics import formation_error_series
from swarm_ctl.record.trajectory import read_trajectory
from swarm_ctl.sim import simulate_mission, to_trajectory

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ("line_formation.yaml", "paper/fig6.yaml")
HOLD = 60.0
LAG = 0.25
WIND = {"speed": 5.0, "direction": "60deg", "gust": 1.0}
WORLDS: dict[str, dict[str, Any]] = {
    "exact, still air": {},
    "noise": {"noise": {}},
    "noise + wind": {"noise": {}, "wind": WIND},
    "noise + wind + resets": {"noise": {}, "wind": WIND, "ekf_resets": {"interval": 60.0}},
}


def _settings(world: dict[str, Any], seed: int) -> dict[str, Any]:
    """The world as ``simulation`` settings (pydantic models, angles parsed)."""
    out: dict[str, Any] = {"lag": LAG, "seed": seed}
    if "noise" in world:
        out["noise"] = Noise(**world["noise"])
    if "wind" in world:
        out["wind"] = Wind(**world["wind"])
    if "ekf_resets" in world:
        out["ekf_resets"] = EkfResets(**world["ekf_resets"])
    return out


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x)))


def simulated(mission: Mission, world: dict[str, Any], seed: int) -> dict[str, float]:
    """RMS and max of the true formation error over the hold, and the law's own RMS."""
    sim = mission.simulation.model_copy(
        update={**_settings(world, seed), "duration": mission.simulation.duration + HOLD}
    )
    result = simulate_mission(mission.model_copy(update={"simulation": sim}))
    p = mission.control_params
    rows = np.arange(len(result.t))
    leader = result.pos[rows, result.leader]
    inside = (result.leader >= 0) & (np.hypot(*(leader - p.target).T) < p.reach_radius)
    arrived = float(result.t[np.argmax(inside)])
    reached = [e.t for e in result.events if isinstance(e, FormationReached)]
    start = max(arrived, min((t for t in reached if t >= arrived), default=arrived))
    if reached and reached[0] < arrived:
        start = arrived
    window = (result.t >= start) & (result.t <= start + HOLD)
    assert result.t[-1] >= start + HOLD, "simulation too short for the hold"
    truth = formation_error_series(to_trajectory(result, mission.vehicle_ids()), p)[window]
    return {
        "rms": _rms(truth),
        "max": float(truth.max()),
        "told_rms": _rms(result.formation_error[window]),
    }


def flown(
    mission_path: Path, world: dict[str, Any], seed: int, tmp: Path, speed: float
) -> dict[str, float] | str:
    """RMS and max of the logged formation error over a 60 s hold flown on the stub, or
    why the flight failed."""
    from tests.fly.conftest import fly_file, lean, variant

    sim = {"lag": LAG, "seed": seed, **world}
    path = lean(mission_path, tmp / "lean.yaml", hold_time=HOLD)
    path = variant(path, tmp / "world.yaml", simulation=sim)
    outcome = asyncio.run(fly_file(path, tmp / "log", speed=speed))
    if not outcome.result.ok:
        return f"failed: {outcome.result.reason}"
    events = [json.loads(x) for x in (outcome.log_dir / "events.jsonl").read_text().splitlines()]
    phase = {e["phase"]: e["t"] for e in events if e["kind"] == "phase"}
    traj = read_trajectory(outcome.log_dir / "trajectory.csv")
    window = (traj.t >= phase["hold"]) & (traj.t <= phase["land"])
    error = formation_error_series(traj, load_mission(path).control_params)[window]
    return {"rms": _rms(error), "max": float(error.max())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stub", action="store_true", help="also fly each on the stub")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--speed", type=float, default=6.0, help="the stub's speed (--stub)")
    args = parser.parse_args()
    head = "| mission | world | simulate: RMS, true (m) | max (m) | RMS, as told (m) |"
    rule = "|---|---|---|---|---|"
    if args.stub:
        head += " stub: RMS, telemetry (m) | max (m) |"
        rule += "---|---|"
    print(head)
    print(rule)
    for name in MISSIONS:
        path = ROOT / "missions" / name
        mission = load_mission(path)
        for label, world in WORLDS.items():
            s = simulated(mission, world, args.seed)
            row = f"| {name} | {label} | {s['rms']:.2f} | {s['max']:.2f} | {s['told_rms']:.2f} |"
            if args.stub:
                with tempfile.TemporaryDirectory() as tmp:
                    f = flown(path, world, args.seed, Path(tmp), args.speed)
                row += f" {f} | |" if isinstance(f, str) else f" {f['rms']:.2f} | {f['max']:.2f} |"
            print(row, flush=True)
    print(f"\nseed {args.seed}; d = 10 m (line_formation) and 60 m (fig6); τ = {LAG} s")


if __name__ == "__main__":
    main()
