"""Control-core benchmark: step time for 9 and 1,000 vehicles, and the fig6 simulation.

Prints, for each case, the compiled step (:class:`swarm_ctl.control.Controller`)
and the same law written as a plain per-vehicle Python loop
(:func:`swarm_ctl.control.reference.reference_law`) measured in the same run, with
their ratio; then the simulated-time / wall-time factor of ``missions/paper/fig6.yaml``.

    .venv/bin/python benchmarks/bench_control.py [--quick]

Targets (issue 2): ≤ 50 µs per step for 9 vehicles, ≤ 2 ms for 1,000 (one core);
fig6 at ≥ 1,000× real time. Timings are wall-clock on whatever else the machine runs:
medians and p90 over many repetitions, after a warm-up (which also loads or compiles
the numba kernels, see ``swarm_ctl/control/jit.py``; compilation is never timed).
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from swarm_ctl.control import Controller, ControlParams
from swarm_ctl.control.reference import reference_law
from swarm_ctl.mission import load_mission
from swarm_ctl.sim import simulate_mission

ROOT = Path(__file__).resolve().parents[1]
FIG6 = ROOT / "missions" / "paper" / "fig6.yaml"


def _time(fn: Callable[[], object], repeats: int, inner: int = 1) -> tuple[float, float]:
    """(median, p90) seconds per call over `repeats` samples of `inner` calls each."""
    for _ in range(max(1, repeats // 10)):
        fn()
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(inner):
            fn()
        samples.append((time.perf_counter() - start) / inner)
    samples.sort()
    return statistics.median(samples), samples[min(len(samples) - 1, int(0.9 * len(samples)))]


def _fig6_state(at: float) -> tuple[ControlParams, np.ndarray, np.ndarray, float]:
    """A real mid-run state of the fig6 mission (robots near obstacles and each other)."""
    mission = load_mission(FIG6)
    result = simulate_mission(mission)
    k = int(np.searchsorted(result.t, at))
    return result.params, result.pos[k].copy(), result.v_cmd[k].copy(), float(result.t[k])


def _swarm_state(params: ControlParams, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """n vehicles spread so that each has a few neighbours inside r_r (≈ 3 on average)."""
    rng = np.random.default_rng(seed)
    side = float(np.sqrt(n * np.pi * params.repulsion_radius**2 / 3.0))
    pos = rng.uniform((-side, 350 - side / 2), (0.0, 350 + side / 2), (n, 2))
    return pos, rng.normal(0.0, 3.0, (n, 2))


def bench_step(
    label: str,
    params: ControlParams,
    pos: np.ndarray,
    vel: np.ndarray,
    t: float,
    repeats: int,
    inner: int,
    base_repeats: int,
) -> None:
    ctrl = Controller(params)
    active = np.ones(pos.shape[0], dtype=bool)
    res, mem = ctrl.step(ctrl.initial_memory(), pos, vel, active, t)
    res, mem = ctrl.step(mem, pos, vel, active, t + 1e-3)  # a steady (non-electing) step
    fast_med, fast_p90 = _time(lambda: ctrl.step(mem, pos, vel, active, t + 1e-3), repeats, inner)
    pl, vl, al = [tuple(p) for p in pos], [tuple(v) for v in vel], active.tolist()
    u_ref = np.array(reference_law(params, pl, vl, al, res.leader))
    assert np.allclose(u_ref, res.u, atol=1e-7), "compiled step disagrees with the loop"
    loop_med, loop_p90 = _time(lambda: reference_law(params, pl, vl, al, res.leader), base_repeats)
    print(
        f"{label:34s} step median {fast_med * 1e6:9.1f} µs  p90 {fast_p90 * 1e6:9.1f} µs   "
        f"loop median {loop_med * 1e6:11.1f} µs  p90 {loop_p90 * 1e6:11.1f} µs   "
        f"speed-up ×{loop_med / fast_med:7.1f}"
    )


def bench_fig6(runs: int) -> None:
    mission = load_mission(FIG6)
    walls = []
    for _ in range(runs):
        start = time.perf_counter()
        simulate_mission(mission)
        walls.append(time.perf_counter() - start)
    wall = statistics.median(walls)
    sim = mission.simulation
    steps = int(sim.duration / sim.dt)
    print(
        f"fig6 simulation: {sim.duration:.0f} s simulated at dt = {sim.dt} s ({steps} steps, "
        f"9 vehicles) in {wall:.3f} s wall (median of {runs}) → ×{sim.duration / wall:.0f} "
        f"real time, {wall / steps * 1e6:.1f} µs per simulated step"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    args = parser.parse_args()
    q = 5 if args.quick else 1
    params, pos, vel, t = _fig6_state(at=100.0)
    bench_step("9 vehicles (fig6 at t=100 s)", params, pos, vel, t, 400 // q, 20, 200 // q)
    params, pos, vel, t = _fig6_state(at=300.0)
    bench_step("9 vehicles (fig6 formed, t=300 s)", params, pos, vel, t, 400 // q, 20, 200 // q)
    pos, vel = _swarm_state(params, 1000, seed=1)
    bench_step("1,000 vehicles (random swarm)", params, pos, vel, 0.0, 200 // q, 1, max(1, 5 // q))
    bench_fig6(runs=max(1, 5 // q))


if __name__ == "__main__":
    main()
