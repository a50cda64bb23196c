"""The live target on the page, in a real headless Chromium: a moving target's marker
moves with it, and a multi-leg mission's page says which leg is flown and draws that
leg's target.

The snapshots are a simulated run of the mission (``simulate``'s own engine), fed to
a real dashboard on 127.0.0.1 as the flight would feed it; waits are on conditions.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

pytest.importorskip("playwright.async_api", reason="Playwright is not installed")

from playwright.async_api import Browser, expect

from swarm_ctl.mission import Mission, load_mission
from swarm_ctl.sim import simulate_mission
from swarm_ctl.sim.engine import SimResult
from swarm_ctl.view import serialize
from swarm_ctl.view.dashboard import Dashboard
from swarm_ctl.view.snapshot import SwarmSnapshot, VehicleView
from tests.view.fakes import ROOT
from tests.view.helpers import Watched, open_page

Make = Callable[..., Any]


def _simulated(name: str, duration: float) -> tuple[Mission, SimResult]:
    mission = load_mission(ROOT / "missions" / f"{name}.yaml")
    sim = mission.simulation.model_copy(update={"duration": duration})
    mission = mission.model_copy(update={"simulation": sim})
    return mission, simulate_mission(mission)


def _snapshots(mission: Mission, res: SimResult) -> list[SwarmSnapshot]:
    """One snapshot per recorded sample, shaped as the flight's (target, leg)."""
    ids = mission.vehicle_ids()
    velocity = np.gradient(res.target, res.t, axis=0)
    out = []
    for k, t in enumerate(res.t.tolist()):
        leader = int(res.leader[k])
        vehicles = tuple(
            VehicleView(
                vehicle_id=ids[i], mode="OFFBOARD", armed=True, link_ok=True,
                x=float(res.pos[k, i, 0]), y=float(res.pos[k, i, 1]), alt=15.0,
                vx=float(res.vel[k, i, 0]), vy=float(res.vel[k, i, 1]), battery=None,
                role="leader" if i == leader else "follower",
            )
            for i in range(len(ids))
        )  # fmt: skip
        target = (float(res.target[k, 0]), float(res.target[k, 1]))
        lead = res.pos[k, leader] if leader >= 0 else np.full(2, math.nan)
        out.append(
            SwarmSnapshot(
                t=t, phase="formation", leader_vehicle_id=ids[leader] if leader >= 0 else None,
                formation_error=float(res.formation_error[k]),
                distance_to_target=float(np.hypot(*(lead - res.target[k]))),
                alpha=float(res.alpha[k]), vehicles=vehicles,
                target=target, target_velocity=(float(velocity[k, 0]), float(velocity[k, 1])),
                leg=int(res.leg[k]), legs=len(mission.route),
            )
        )  # fmt: skip
    return out


async def _feed(dash: Dashboard, page: Watched, snaps: list[SwarmSnapshot]) -> None:
    """Every snapshot in turn, each once the page has drawn the one before: the page
    sees the whole run however slow the machine is."""
    for snap in snaps:
        dash.snapshot(snap)
        await page.until("s.drawnFrameT === arg", round(snap.t, 3))


def _on_track(point: list[float], track: np.ndarray) -> float:
    """Distance [m] of ``point`` from the polyline ``track`` (K, 2)."""
    p, a, b = np.asarray(point), track[:-1], track[1:]
    ab = b - a
    s = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    return float(np.min(np.hypot(*(a + s[:, None] * ab - p).T)))


async def test_a_moving_targets_marker_moves_along_its_track(
    make_dashboard: Make, browser: Browser
) -> None:
    mission, res = _simulated("moving_target", 90.0)
    snaps = _snapshots(mission, res)[::40]  # every 4 s of flight
    dash = await make_dashboard(scene=serialize.scene(mission))
    page = await open_page(browser, dash.url)
    await page.until("s.mission === 'moving_target'")
    track = mission.route[0].track
    assert track is not None
    path = np.array([w.position for w in track])
    drawn = []
    for snap in snaps:
        await _feed(dash, page, [snap])
        drawn.append(await page.state("targetDrawn"))
        # drawn where the snapshot says the target is now, which is on the mission's track
        assert drawn[-1] == pytest.approx(list(snap.target), abs=1e-3)
        assert _on_track(drawn[-1], path) < 0.01
    # it moved east, turned north and stopped at the track's end, far from where it began
    assert drawn[0] == pytest.approx([100.0, 60.0], abs=0.01)
    assert max(p[0] for p in drawn) == pytest.approx(220.0, abs=0.01)
    assert drawn[-1] == pytest.approx([220.0, 150.0], abs=0.01)
    assert len({tuple(p) for p in drawn}) > 5
    await expect(page.page.locator("#leg-field")).to_be_hidden()  # one leg: no "leg 1/1"
    assert page.errors == []


async def test_a_multi_leg_flight_shows_its_leg_and_draws_that_legs_target(
    make_dashboard: Make, browser: Browser
) -> None:
    mission, res = _simulated("legs_survey", 80.0)
    snaps = _snapshots(mission, res)
    starts = [int(np.argmax(res.leg == k)) for k in range(3)]
    assert res.leg[starts[2]] == 2, "the simulated run reaches the third leg"
    dash = await make_dashboard(scene=serialize.scene(mission))
    page = await open_page(browser, dash.url)
    leg_text = page.page.get_by_test_id("leg")
    for k, at in enumerate(starts):
        await _feed(dash, page, [snaps[at + 1]])
        await expect(leg_text).to_have_text(f"{k + 1}/3")
        assert await page.state("leg") == k
        want = mission.route[k].position
        assert await page.state("targetDrawn") == pytest.approx(list(want), abs=1e-3)
        # the other legs' targets drawn faintly beside it
        assert await page.state("otherLegsDrawn") == [j for j in range(3) if j != k]
    assert page.errors == []
