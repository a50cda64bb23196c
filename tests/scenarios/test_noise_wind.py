"""``simulate`` under estimator noise, estimator resets and wind: the formation reaches
the target and holds there without spinning, flapping or closing on itself, and the
models are seeded and do what they say (docs/simulation.md, "Noise and wind")."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from swarm_ctl.control import Controller, FormationLost, FormationReached, LeaderChanged
from swarm_ctl.mission import EkfResets, Mission, MissionError, Noise, Wind, load_mission
from swarm_ctl.safety.envelope import Envelope
from swarm_ctl.sim import SimResult, simulate_mission
from swarm_ctl.sim.engine import advance
from swarm_ctl.sim.environment import SimEnvironment

ROOT = Path(__file__).resolve().parents[2]
LAG = 0.25  # the stub's velocity time constant
HOLD = 60.0


def _with(mission: Mission, **simulation: Any) -> Mission:
    sim = mission.simulation.model_copy(update=simulation)
    return mission.model_copy(update={"simulation": sim})


def _noisy_line(seed: int = 0, **extra: Any) -> Mission:
    mission = load_mission(ROOT / "missions" / "line_formation.yaml")
    settings: dict[str, Any] = {
        "duration": 100.0,
        "lag": LAG,
        "seed": seed,
        "noise": Noise(),
        "ekf_resets": EkfResets(interval=30.0),
        "wind": Wind(speed=5.0, direction="60deg", gust=1.0),  # type: ignore[arg-type]
    }
    return _with(mission, **{**settings, **extra})


def _arrival(mission: Mission, result: SimResult) -> float:
    """First sample with the leader inside the reach radius (true position)."""
    p = mission.control_params
    rows = np.arange(len(result.t))
    leader = result.pos[rows, result.leader]
    inside = np.hypot(*(leader - p.target).T) < p.reach_radius
    return float(result.t[np.argmax(inside)])


def test_under_noise_resets_and_wind_the_line_holds_at_the_target() -> None:
    """line_formation in 0.3 m of estimator noise, a reset every 30 s per vehicle and a
    5 m/s wind with 1 m/s gusts: reached once and never lost, one leader, the leader
    stays inside the reach radius through a 60 s hold (so the line's heading is the
    approach line's), the true shape within 2 m, and no pair ever inside the envelope's
    separation distance (so the separation monitor has nothing to fire on)."""
    mission = _noisy_line()
    result = simulate_mission(mission)
    kinds = [type(e) for e in result.events]
    assert kinds.count(FormationReached) == 1 and FormationLost not in kinds
    assert LeaderChanged not in kinds[1:]  # the first leader election only
    arrived = _arrival(mission, result)
    assert arrived + HOLD <= result.t[-1]
    hold = (result.t >= arrived + 5.0) & (result.t <= arrived + HOLD)
    p = mission.control_params
    rows = np.flatnonzero(hold)
    leader = result.pos[rows, result.leader[rows]]
    assert np.hypot(*(leader - p.target).T).max() < p.reach_radius
    assert np.all(result.leader[rows] == result.leader[rows[0]])
    assert result.true_error[hold].max() < 2.0
    floor = Envelope.from_mission(mission).min_separation
    pos = result.pos
    gaps = np.hypot(*(pos[:, :, None, :] - pos[:, None, :, :]).transpose(3, 0, 1, 2))
    gaps[:, np.arange(pos.shape[1]), np.arange(pos.shape[1])] = np.inf
    assert gaps.min() > floor
    # every reset the stub-like environment made, the controller's estimate found
    made = np.bincount([row for _, row in result.resets], minlength=5)
    assert made.sum() >= 5 and result.resets_detected.tolist() == made.tolist()


def test_simulate_draws_from_its_seed() -> None:
    runs = [simulate_mission(_noisy_line(seed, duration=10.0)) for seed in (1, 1, 2)]
    assert np.array_equal(runs[0].pos, runs[1].pos)
    assert not np.allclose(runs[0].pos, runs[2].pos)


def test_without_models_simulate_is_what_it_was() -> None:
    """All off: no environment, and the told error is the true one."""
    mission = load_mission(ROOT / "missions" / "line_formation.yaml")
    assert SimEnvironment.from_settings(5, mission.simulation) is None
    result = simulate_mission(_with(mission, duration=5.0))
    assert np.array_equal(result.true_error, result.formation_error)


def test_noise_near_the_target_cannot_turn_the_line() -> None:
    """The leader jittering by 0.3 m around the target (inside r^τ): every step's line
    lies along the approach line turned by δ_d, to rounding."""
    mission = load_mission(ROOT / "missions" / "line_formation.yaml")
    p = mission.control_params
    controller = Controller(p)
    memory = controller.initial_memory()
    rng = np.random.default_rng(2)
    rows = np.arange(5)
    nodes_at_rest = p.target + np.outer(rows, p.spacing * np.array([0.0, 1.0]))  # δ 90°, β 0°
    heading = p.approach_angle + p.angle
    for k in range(200):
        pos = nodes_at_rest + 0.3 * rng.standard_normal((5, 2))
        res, memory = controller.step(memory, pos, np.zeros((5, 2)), np.ones(5, bool), k * 0.05)
        line = res.nodes[-1] - res.nodes[0]
        assert math.atan2(line[1], line[0]) == pytest.approx(heading, abs=1e-9)
        assert res.leader == 0


def _hover(env: SimEnvironment, integral: bool) -> tuple[complex, complex, float]:
    """30 s of one vehicle told to hover (v_cmd = 0): final position, velocity, and the
    farthest it was blown (east/north as a complex number)."""
    z, v = np.zeros(1, complex), np.zeros(1, complex)
    decay = math.exp(-0.05 / LAG)
    pushed = 0.0
    for k in range(600):
        vel = np.array([[v[0].real, v[0].imag]])
        c = env.command(np.zeros((1, 2)), vel, LAG, 0.05)
        if not integral:
            env.vel_int[:] = 0.0
        advance(z, v, c[:, 0] + 1j * c[:, 1], 0.05, LAG, decay)
        env.step((k + 1) * 0.05, 0.05)
        pushed = max(pushed, abs(z[0]))
    return complex(z[0]), complex(v[0]), pushed


def test_wind_pushes_and_the_velocity_loop_fights_it() -> None:
    """One vehicle told to hover in 5 m/s of steady wind toward east: blown off by
    metres, then stopped by the loop's integral term; without that term it would drift
    at drag·w·τ/(1 + drag·τ) for ever."""
    wind = Wind(speed=5.0, gust=0.0)
    z, v, pushed = _hover(SimEnvironment(1, wind=wind), integral=True)
    assert pushed > 1.0 and abs(v) < 0.01
    assert z.real > 1.0 and abs(z.imag) < 1e-9  # downwind: toward 0deg = east
    _, drift, _ = _hover(SimEnvironment(1, wind=wind), integral=False)
    tau, drag = LAG, wind.drag
    # (the drag is held over each 50 ms period: 1 % below the continuous figure)
    assert drift.real == pytest.approx(drag * 5.0 * tau / (1 + drag * tau), rel=0.02)


def test_wind_without_a_lag_is_refused(tmp_path: Path) -> None:
    """An ideal vehicle (lag 0) flies its setpoint exactly: wind could not push it, so
    the file is refused, with one line naming the field."""
    text = (ROOT / "missions" / "line_formation.yaml").read_text()
    path = tmp_path / "windy.yaml"
    path.write_text(text.replace("  dt: 0.05", "  dt: 0.05\n  wind: {speed: 4.0}"))
    with pytest.raises(MissionError) as err:
        load_mission(path)
    (problem,) = err.value.problems
    assert problem.startswith(f"{path}: simulation") and "simulation.lag must be > 0" in problem
