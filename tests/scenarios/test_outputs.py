"""Simulator outputs: the incremental trajectory CSV, metrics from arrays, run_simulation."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from swarm_ctl.control import Circle, ControlParams, LeaderChanged
from swarm_ctl.mission import load_mission
from swarm_ctl.record.metrics import compute_metrics, formation_error_series
from swarm_ctl.record.trajectory import HEADER, Trajectory, TrajectoryWriter, read_trajectory
from swarm_ctl.sim import run_simulation

Params = Callable[..., ControlParams]  # the ``params`` fixture


ROOT = Path(__file__).resolve().parents[2]


def _traj(pos: np.ndarray, leader: int = 0, dt: float = 1.0) -> Trajectory:
    n_t, n = pos.shape[:2]
    return Trajectory(
        t=np.asarray(np.arange(n_t) * dt, dtype=np.float64),
        ids=np.arange(1, n + 1),
        pos=pos,
        vel=np.zeros_like(pos),
        leader=np.full(n_t, leader),
    )


def test_writer_flushes_each_sample_and_reads_back(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    pos = np.array([[0.0, 1.0], [2.0, 3.0]])
    vel = np.array([[0.5, 0.0], [0.0, -0.5]])
    with TrajectoryWriter(path, [7, 9]) as writer:
        writer.write(0.0, pos, vel, leader=1)
        lines = path.read_text().splitlines()  # visible before close: flushed
        assert lines[0] == ",".join(HEADER)
        assert lines[1:] == [
            "0.000,7,0.0000,1.0000,0.5000,0.0000,0",
            "0.000,9,2.0000,3.0000,0.0000,-0.5000,1",
        ]
        writer.write(0.1, pos + 1, vel, leader=0)
    traj = read_trajectory(path)
    assert traj.ids.tolist() == [7, 9]
    np.testing.assert_allclose(traj.t, [0.0, 0.1])
    np.testing.assert_allclose(traj.pos[1], pos + 1)
    np.testing.assert_allclose(traj.vel[0], vel)
    assert traj.leader.tolist() == [1, 0]


def test_reader_rejects_a_foreign_header(tmp_path: Path) -> None:
    path = tmp_path / "bad.csv"
    path.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="expected header"):
        read_trajectory(path)


def test_metrics_count_collision_episodes_and_clearances(params: Params) -> None:
    # two vehicles approach, touch (1 m < safety 2 m) for two samples, part, touch again
    gaps = [10.0, 1.0, 1.5, 10.0, 1.0]
    pos = np.array([[[0.0, 0.0], [gap, 0.0]] for gap in gaps])
    p = params(target=(100.0, 0.0), obstacles=(Circle((0.0, 5.0), 2.0),))
    metrics = compute_metrics(_traj(pos), p, safety_radius=2.0)
    assert metrics["min_pairwise_distance"] == pytest.approx(1.0)
    assert metrics["collisions"]["vehicle_vehicle"] == 2
    assert metrics["min_obstacle_clearance"] == pytest.approx(3.0)  # vehicle 1 at 5 − 2
    assert metrics["collisions"]["vehicle_obstacle"] == 0
    assert metrics["duration"] == pytest.approx(4.0)


def test_formation_error_and_time_to_formation_from_positions(params: Params) -> None:
    p = params(target=(1000.0, 0.0))  # heading east, δ_d = 90°: nodes north of the leader
    formed = [[0.0, 0.0], [0.0, 60.0], [0.0, 120.0]]
    off = [[0.0, 0.0], [0.0, 60.0], [40.0, 120.0]]
    pos = np.array([off, off, formed], dtype=float)
    err = formation_error_series(_traj(pos), p)
    assert err.tolist() == pytest.approx([40.0, 40.0, 0.0])
    metrics = compute_metrics(_traj(pos), p, safety_radius=2.0)
    assert metrics["time_to_formation"] == pytest.approx(2.0)
    assert metrics["final_formation_error"] == pytest.approx(0.0)


def test_a_dropped_vehicle_leaves_the_formation_figures_but_not_the_distances(
    params: Params,
) -> None:
    """Vehicle 4 left at t = 1 and hovers 10 m off the leader: the three others formed a
    row of three, which is what the formation figures judge from then on; its position
    still counts for the distances while it is known."""
    p = params(target=(1000.0, 0.0))  # heading east, δ_d = 90°: nodes north of the leader
    row = [[0.0, 0.0], [0.0, 60.0], [0.0, 120.0]]
    away = [10.0, 0.0]
    pos = np.array([[*row, [0.0, 180.0]], [*row, away], [*row, away]], dtype=float)
    metrics = compute_metrics(_traj(pos), p, safety_radius=2.0, dropped={4: 1.0})
    assert metrics["final_formation_error"] == pytest.approx(0.0)
    assert metrics["time_to_formation"] == pytest.approx(0.0)
    assert (metrics["vehicles"], metrics["vehicles_in_formation"]) == (4, 3)
    assert metrics["dropped"] == [4]
    assert metrics["min_pairwise_distance"] == pytest.approx(10.0)
    # judged as if it were still in the formation, the row of four is never complete
    everyone = compute_metrics(_traj(pos), p, safety_radius=2.0)
    assert everyone["final_formation_error"] == pytest.approx(60.0)


def test_leader_changes_from_events_or_from_the_leader_column(params: Params) -> None:
    pos = np.zeros((3, 2, 2))
    pos[:, 1] = [0.0, 100.0]
    traj = Trajectory(np.arange(3.0), np.array([4, 5]), pos, pos * 0, np.array([0, 0, 1]))
    p = params()
    events = [LeaderChanged(0.0, -1, 0, "initial"), LeaderChanged(2.0, 0, 1, "trapped")]
    with_events = compute_metrics(traj, p, 1.0, events)["leader_changes"]
    assert with_events == [{"t": 2.0, "old": 4, "new": 5, "reason": "trapped"}]
    derived = compute_metrics(traj, p, 1.0)["leader_changes"]
    assert derived == [{"t": 2.0, "old": 4, "new": 5, "reason": "unknown"}]


def test_run_simulation_writes_csv_metrics_events_and_plots(tmp_path: Path) -> None:
    mission = load_mission(ROOT / "missions" / "line_formation.yaml")
    short = mission.model_copy(
        update={"simulation": mission.simulation.model_copy(update={"duration": 10.0})}
    )
    metrics = run_simulation(short, tmp_path, progress=False)
    for name in ("trajectory.csv", "metrics.json", "events.json", "trajectories.png", "alpha.png"):
        assert (tmp_path / name).stat().st_size > 0
    assert json.loads((tmp_path / "metrics.json").read_text()) == metrics
    traj = read_trajectory(tmp_path / "trajectory.csv")
    assert traj.ids.tolist() == [1, 2, 3, 4, 5]
    assert traj.t.size == 101  # 0 … 10 s every 0.1 s
    assert (np.diff(traj.t) > 0).all()
    assert metrics["collisions"]["total"] == 0 and math.isfinite(metrics["min_pairwise_distance"])
    assert metrics["realtime_factor"] > 1.0
