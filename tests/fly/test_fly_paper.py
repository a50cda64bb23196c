"""The paper's obstacle and leader-trap scenarios flown over MAVLink through the stub.

The stub's vehicles follow velocity setpoints with a 0.25 s lag and the controller sees
them through telemetry, so the comparison is with the simulator given the same lag.
What must agree: leader, trip time, approach angle, formation time (fig6), the trap
hand-over (who, when) and the old leader's escape (fig8), obstacle clearance above the
safety radius, no collision in the stub's ground truth.
"""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from playwright.async_api import expect

from swarm_ctl.flight.outcome import Exit
from swarm_ctl.mission import load_mission
from swarm_ctl.record.metrics import compute_metrics
from swarm_ctl.record.trajectory import read_trajectory
from swarm_ctl.sim import simulate, to_trajectory
from tests.fly.conftest import ROOT, fly_file, lean

PAPER = ROOT / "missions" / "paper"
STUB_LAG = 0.25  # sitl_stub's velocity time constant


def simulate_like_the_stub(path: Path) -> dict[str, Any]:
    m = load_mission(path)
    p = m.control_params
    r = simulate(p, m.start_positions(), m.simulation.duration, m.simulation.dt, lag=STUB_LAG)
    return compute_metrics(to_trajectory(r, m.vehicle_ids()), p, m.safety_radius, r.events)


def fly_and_simulate(name: str, tmp: Path, **flight: object) -> tuple[Any, dict[str, Any]]:
    path = lean(PAPER / f"{name}.yaml", tmp / f"{name}.yaml", **flight)
    outcome = asyncio.run(fly_file(path, tmp / "log", speed=6.0))
    return outcome, simulate_like_the_stub(path)


def assert_common(out: Any, sim: dict[str, Any]) -> None:
    r, m = out.result, out.metrics
    assert r.ok, r.reason
    assert r.arrived and not r.drops
    # formed at the target, everyone down, nothing hit: exit 0
    assert out.verdict.code is Exit.OK, out.verdict.reasons()
    assert m["collisions"]["total"] == 0
    assert out.stub_report["collisions"] == []  # the stub's ground truth agrees
    assert m["min_pairwise_distance"] > 25.0  # d = 60: nobody came near anybody
    assert abs(m["alpha_at_reach_deg"]) < 2.0
    assert m["time_to_target"] == pytest.approx(sim["time_to_target"], rel=0.1)
    # Obstacles: the simulation with the stub's lag keeps ~13 units clear (15 ideal);
    # flown, 12.3-12.9 measured. The paper missions' safety radius is 10.
    clearance = m["min_obstacle_clearance"]
    assert clearance is None or clearance > load_mission(PAPER / "fig6.yaml").safety_radius


def test_fig6_obstacles(tmp_path: Path) -> None:
    out, sim = fly_and_simulate("fig6", tmp_path, formation_timeout=200.0)
    assert_common(out, sim)
    m = out.metrics
    assert m["leader_changes"] == sim["leader_changes"] == []
    assert m["time_to_formation"] is not None and sim["time_to_formation"] is not None
    # measured over repeated flights: 191-261 s flown vs 203 s simulated with the lag;
    # the node swaps around the obstacles take a different course each time
    assert m["time_to_formation"] == pytest.approx(sim["time_to_formation"], rel=0.4)


@pytest.fixture(scope="module")
def fig8(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, dict[str, Any]]:
    return fly_and_simulate("fig8", tmp_path_factory.mktemp("fig8"), formation_timeout=200.0)


def test_fig8_trapped_leader_is_replaced(fig8: tuple[Any, dict[str, Any]]) -> None:
    out, sim = fig8
    assert_common(out, sim)
    traj = read_trajectory(out.log_dir / "trajectory.csv")
    (change,) = out.metrics["leader_changes"]
    (sim_change,) = sim["leader_changes"]
    assert change["reason"] == sim_change["reason"] == "trapped"
    assert (change["old"], change["new"]) == (sim_change["old"], sim_change["new"])
    assert change["t"] - traj.t[0] == pytest.approx(sim_change["t"], abs=10.0)


def test_fig8_old_leader_escapes_and_rejoins(fig8: tuple[Any, dict[str, Any]]) -> None:
    # The old leader escapes only because the stub honours MPC_ACC_HOR_MAX as PX4 does
    # (with PX4's default acceleration it dithers at the edge of the U's detection range).
    out, _ = fig8
    traj = read_trajectory(out.log_dir / "trajectory.csv")
    (change,) = out.metrics["leader_changes"]
    # the old leader escaped the U (x 400..460, y 300..400) and rejoined the line: it
    # ends within one spacing of a node of the final row (δ_d = 90° from the target)
    m = load_mission(PAPER / "fig8.yaml")
    d, target = m.formation.spacing, np.array(m.target.position)
    nodes = target + np.outer(np.arange(m.vehicles.n), (0.0, d))
    track = traj.pos[:, list(traj.ids).index(change["old"])]
    x, y = track[:, 0], track[:, 1]
    inside_u = (x > 400) & (x < 460) & (y > 300) & (y < 400)
    assert inside_u.any() and not inside_u[-1]
    assert np.hypot(*(nodes - track[-1]).T).min() < d


def test_stub_lag_is_what_the_comparison_assumes() -> None:
    from sitl_stub.dynamics import Fleet

    assert Fleet(1).tau == STUB_LAG


async def test_fig8_hand_over_shows_on_the_dashboard(
    fig8: tuple[Any, dict[str, Any]], browser: Any
) -> None:
    """The fig8 flight's log replayed into the dashboard, in a real Chromium: the event log
    shows the trapped leader's hand-over, and the map has the whole formation."""
    from swarm_ctl.view import serialize
    from swarm_ctl.view.dashboard import Dashboard
    from swarm_ctl.view.replay import Replay
    from tests.view.helpers import open_page

    out, _ = fig8
    (change,) = out.metrics["leader_changes"]
    player = Replay.open(out.log_dir)
    dash = Dashboard(serialize.scene(player.log.mission, "replay"), port=0, replay=player)
    player.seek(change["t"] + 5.0)
    play = asyncio.create_task(player.run([dash], speed=1.0, hold_at_end=True))
    try:
        while dash.port == 0:
            await asyncio.sleep(0.01)
        page = await open_page(browser, dash.url)
        text = f"leader {change['old']} → {change['new']} (trapped)"
        await page.until("s.events.some(e => e.kind === 'leader_change' && e.reason === 'trapped')")
        await expect(page.page.get_by_test_id("event-log")).to_contain_text(text)
        await page.until("s.vehicleCount === 9 && s.nodeCount === 9")
        await expect(page.page.get_by_test_id("leader")).to_have_text(str(change["new"]))
        assert page.errors == []
    finally:
        player.stop()
        await play
