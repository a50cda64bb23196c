"""The dashboard in a real headless Chromium while ``fly`` flies the default mission on
the bundled stub: what an operator sees, and Land all from the page landing every vehicle.

Every wait is on a condition (Playwright's ``wait_for_function``/``expect``), never for a
fixed time.
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

pytest.importorskip("playwright.async_api", reason="Playwright is not installed")

from playwright.async_api import Browser, expect

from swarm_ctl.flight.operator import OperatorChannel
from swarm_ctl.mission import load_mission
from swarm_ctl.view import serialize
from swarm_ctl.view.dashboard import Dashboard
from tests.fly.conftest import ROOT, fly_file, lean
from tests.view.helpers import open_page, own, until

DEFAULT = ROOT / "missions" / "line_formation.yaml"


async def test_an_operator_watches_the_flight_and_lands_it_from_the_page(
    tmp_path: Path, browser: Browser
) -> None:
    path = lean(DEFAULT, tmp_path / "line_formation.yaml")
    mission = load_mission(path)
    channel = OperatorChannel()
    scene = serialize.scene(mission, "fly", commands_allowed=True)
    dash = Dashboard(scene, port=0, on_action=channel.command)
    flight = asyncio.create_task(
        fly_file(path, tmp_path / "log", speed=3.0, viewers=[dash], operator=channel)
    )
    await until(lambda: dash.port != 0 or flight.done(), timeout=60.0, what="dashboard up")
    assert not flight.done()
    page = await open_page(browser, dash.url)
    n = mission.vehicles.n
    # the swarm in formation: every vehicle and node drawn, the leader marked, moving
    await page.until("s.phase === 'formation' && s.vehicleCount === arg && s.nodeCount === arg", n)
    x0 = (await page.state("positions"))["1"][0]
    await page.until("Math.abs(s.positions[1][0] - arg) > 1.0", x0)
    await expect(page.page.get_by_test_id("leader")).to_have_text("1")
    await expect(page.page.get_by_test_id("event-log")).to_contain_text("leader")
    # Land all, confirmed: the flight ends in it and every stub vehicle lands
    await page.page.get_by_test_id("action-land").click()
    await page.page.get_by_test_id("confirm-ok").click()
    await expect(page.page.get_by_test_id("action-result")).to_contain_text("land all")
    await page.until("s.events.some(e => e.kind === 'operator' && e.action === 'land')")
    out = await asyncio.wait_for(flight, 120.0)
    assert not out.result.ok and out.result.reason == "operator: land all"
    assert out.stub_report is not None
    for v in out.stub_report["vehicles"]:
        # landed and disarmed: PX4 returns to the last armable mode chosen, OFFBOARD
        assert v["mode"] == "OFFBOARD" and not v["armed"], v
        assert v["position"][2] == pytest.approx(0.0, abs=0.05)
    assert page.requests and all(own(dash, url) for url in page.requests), page.requests
    assert page.errors == []
