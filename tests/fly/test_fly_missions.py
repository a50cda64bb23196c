"""Every shipped mission flown over MAVLink through the stub does what it promises, and
what `simulate` with the stub's velocity lag says it will.

The promise of a mission file: the leader reaches the target, the formation is reached
within the file's own ``formation_timeout`` after that (never raised here), the hold is
steady (no "lost" during it, the formation error small), nobody comes closer than the
safety radius in the stub's ground truth, every vehicle lands. The comparison with
`simulate` (lag τ = 0.25 s, the controller looking τ ahead as in flight): leader changes
(who, why, when), the trip time, the formation time, clearances.

Measured over repeated runs on this 2-core machine (speed 6, one flight at a time), the
flown times stay within a few percent of the simulated ones; the tolerances below leave
room for a loaded machine.
"""

from __future__ import annotations

import asyncio
import json
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from swarm_ctl.control import FormationReached
from swarm_ctl.flight.outcome import Exit
from swarm_ctl.mission import Mission, load_mission
from swarm_ctl.record.metrics import compute_metrics, formation_error_series
from swarm_ctl.record.trajectory import Trajectory, read_trajectory
from swarm_ctl.sim import SimResult, simulate_mission, to_trajectory
from swarm_ctl.view.mqtt import Backoff, MqttPublisher
from tests.fly.conftest import ROOT, fly_file, lean
from tests.view.mqtt.broker import MOSQUITTO, Broker, Heard, Listener

STUB_LAG = 0.25  # sitl_stub's velocity time constant (asserted below)
SPEED = 6.0
#: flown with an MQTT publisher to a real mosquitto and a subscriber: its leader
#: hand-over must reach other machines as it happens
PUBLISHED = "paper/fig8.yaml"
#: Every shipped mission the bundled stub can fly (the compose_* files name the docker
#: stack's links; tests/test_docker.py holds them to line_formation.yaml).
MISSIONS = sorted(
    str(p.relative_to(ROOT / "missions"))
    for p in (ROOT / "missions").rglob("*.yaml")
    if not p.name.startswith("compose_")
)


@dataclass(frozen=True)
class Flown:
    mission: Mission
    outcome: Any
    metrics: dict[str, Any]
    traj: Trajectory
    events: list[dict[str, Any]]
    sim: SimResult
    sim_metrics: dict[str, Any]
    heard: list[Heard] = field(default_factory=list)  # what an MQTT subscriber got

    def phase_start(self, phase: str) -> float:
        return next(e["t"] for e in self.events if e["kind"] == "phase" and e["phase"] == phase)


@cache
def _flown(name: str, tmp: Path) -> Flown | BaseException:
    """Flown once: a flight that raised is remembered as its exception, not re-flown."""
    try:
        return _fly(name, tmp)
    except Exception as exc:  # re-raised by every test that asks for the flight
        return exc


def _fly(name: str, tmp: Path) -> Flown:
    tmp.mkdir(parents=True, exist_ok=True)
    path = lean(ROOT / "missions" / name, tmp / Path(name).name)
    mission = load_mission(path)
    heard: list[Heard] = []
    if name == PUBLISHED and Path(MOSQUITTO).exists():
        outcome = asyncio.run(_fly_published(path, mission, tmp, heard))
    else:
        outcome = asyncio.run(fly_file(path, tmp / "log", speed=SPEED))
    log = outcome.log_dir
    events = [json.loads(line) for line in (log / "events.jsonl").read_text().splitlines()]
    sim = simulate_mission(mission, lag=STUB_LAG)
    sim_metrics = compute_metrics(
        to_trajectory(sim, mission.vehicle_ids()), sim.params, mission.safety_radius, sim.events
    )
    traj = read_trajectory(log / "trajectory.csv")
    return Flown(mission, outcome, outcome.metrics, traj, events, sim, sim_metrics, heard)


async def _fly_published(path: Path, mission: Mission, tmp: Path, heard: list[Heard]) -> Any:
    """The flight with an MQTT publisher (a real mosquitto) and a subscriber on ``#``
    that stays until the final status arrives."""
    broker = Broker(tmp / "broker")
    await asyncio.to_thread(broker.start)
    try:
        pub = MqttPublisher(broker.url(), mission, backoff=Backoff(0.1, 0.5))
        async with Listener(broker.url()).running() as sub:
            outcome = await fly_file(path, tmp / "log", speed=SPEED, viewers=[pub])
            await sub.until(lambda: _status(sub.heard) == "done", what="the final status")
        heard.extend(sub.heard)
        return outcome
    finally:
        broker.kill()


def _status(heard: list[Heard]) -> str | None:
    status = [m for m in heard if m.topic.endswith("/status")]
    return status[-1].payload["state"] if status else None


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """``flown(name)``: the mission ``missions/NAME`` flown once per test module."""
    root = tmp_path_factory.mktemp("missions")

    def get(name: str) -> Flown:
        run = _flown(name, root / name.replace("/", "_"))
        if isinstance(run, BaseException):
            raise run
        return run

    return get


def test_stub_lag_is_what_the_comparison_assumes() -> None:
    from sitl_stub.dynamics import Fleet

    assert Fleet(1).tau == STUB_LAG
    for name in MISSIONS:  # the controller looks as far ahead as the stub lags
        assert load_mission(ROOT / "missions" / name).flight.response_time == STUB_LAG


@pytest.mark.parametrize("name", MISSIONS)
def test_simulated_with_the_lag_the_mission_keeps_its_promise(name: str) -> None:
    """The formation is reached within formation_timeout of the leader's arrival and
    within the simulated duration, and is never lost again."""
    mission = load_mission(ROOT / "missions" / name)
    sim = simulate_mission(mission, lag=STUB_LAG)
    metrics = compute_metrics(
        to_trajectory(sim, mission.vehicle_ids()), sim.params, mission.safety_radius, sim.events
    )
    arrived = metrics["time_to_target"]
    assert arrived is not None
    reached = [e.t for e in sim.events if isinstance(e, FormationReached)]
    assert reached and reached[0] <= arrived + mission.flight.formation_timeout
    assert [type(e).__name__ for e in sim.events if "Formation" in type(e).__name__] == [
        "FormationReached"
    ]
    assert metrics["collisions"]["total"] == 0


@pytest.mark.parametrize("name", MISSIONS)
def test_flown_mission_keeps_its_promise(flown: Any, name: str) -> None:
    run: Flown = flown(name)
    r, m = run.outcome.result, run.metrics
    assert r.ok, r.reason
    assert run.outcome.verdict.code is Exit.OK, run.outcome.verdict.line(name, run.outcome.log_dir)
    assert str(r.phase) == "done" and r.arrived and not r.drops
    hold = next(e for e in run.events if e["kind"] == "phase" and e["phase"] == "hold")
    assert hold["formed"] is True, "the hold began on formation_timeout, unformed"
    assert m["collisions"]["total"] == 0
    assert run.outcome.stub_report["collisions"] == []  # the stub's ground truth agrees
    assert m["min_pairwise_distance"] > run.mission.safety_radius
    clearance = m["min_obstacle_clearance"]
    assert clearance is None or clearance > run.mission.safety_radius
    for v in run.outcome.stub_report["vehicles"]:
        assert not v["armed"], v


@pytest.mark.parametrize("name", MISSIONS)
def test_the_hold_is_steady(flown: Any, name: str) -> None:
    """During the hold: no "lost"/"reached" flapping, and the formation error stays
    below 0.5 m at drone scale (d = 10 m) and below 0.05·d at the paper's d = 60."""
    run: Flown = flown(name)
    start, end = run.phase_start("hold"), run.phase_start("land")
    flaps = [e for e in run.events if e["kind"] == "formation" and start <= e["t"] <= end]
    assert flaps == []
    params = run.mission.control_params
    window = (run.traj.t >= start) & (run.traj.t <= end)
    assert window.sum() >= 10
    error = formation_error_series(run.traj, params)[window]
    bound = 0.5 if params.spacing <= 10.0 else 0.05 * params.spacing
    assert error.max() < bound, error.max()


@pytest.mark.parametrize("name", MISSIONS)
def test_flown_matches_simulate_with_the_lag(flown: Any, name: str) -> None:
    """Times from the start of the formation phase (flight) and t = 0 (simulation)."""
    run: Flown = flown(name)
    m, sim = run.metrics, run.sim_metrics
    assert abs(m["alpha_at_reach_deg"]) < 2.0 and abs(sim["alpha_at_reach_deg"]) < 2.0
    assert m["time_to_target"] == pytest.approx(sim["time_to_target"], rel=0.1)
    assert m["time_to_formation"] is not None and sim["time_to_formation"] is not None
    assert m["time_to_formation"] == pytest.approx(sim["time_to_formation"], rel=0.15)
    t0 = float(run.traj.t[0])
    flown_changes = [(c["old"], c["new"], c["reason"]) for c in m["leader_changes"]]
    sim_changes = [(c["old"], c["new"], c["reason"]) for c in sim["leader_changes"]]
    assert flown_changes == sim_changes
    for fc, sc in zip(m["leader_changes"], sim["leader_changes"], strict=True):
        assert fc["t"] - t0 == pytest.approx(sc["t"], abs=10.0)
    if sim["min_obstacle_clearance"] is not None:
        assert m["min_obstacle_clearance"] == pytest.approx(sim["min_obstacle_clearance"], abs=5.0)


def test_fig8_old_leader_escapes_the_u_and_rejoins(flown: Any) -> None:
    run: Flown = flown("paper/fig8.yaml")
    (change,) = run.metrics["leader_changes"]
    assert change["reason"] == "trapped"
    m = run.mission
    d, target = m.formation.spacing, np.array(m.target.position)
    nodes = target + np.outer(np.arange(m.vehicles.n), (0.0, d))  # the final row, δ_d = 90°
    track = run.traj.pos[:, list(run.traj.ids).index(change["old"])]
    x, y = track[:, 0], track[:, 1]
    inside_u = (x > 400) & (x < 460) & (y > 300) & (y < 400)
    assert inside_u.any() and not inside_u[-1]
    assert np.hypot(*(nodes - track[-1]).T).min() < 0.1 * d
    # and nobody else is left in the U: every vehicle ends on a node
    ends = run.traj.pos[-1]
    assert max(np.hypot(*(nodes - p).T).min() for p in ends) < 0.1 * d


def test_fig8_hand_over_reaches_an_mqtt_subscriber(flown: Any) -> None:
    """The trapped leader's replacement, as a subscriber on another machine gets it:
    the event, then the formation's leader and the new leader's own state."""
    if not Path(MOSQUITTO).exists():
        pytest.skip(f"no mosquitto at {MOSQUITTO} (apt-get install mosquitto)")
    heard = flown(PUBLISHED).heard

    def on(suffix: str) -> list[Heard]:
        return [m for m in heard if m.topic.endswith(suffix)]

    changes = [m.payload for m in on("/events") if m.payload["kind"] == "leader_change"]
    trapped = [c for c in changes if c["reason"] == "trapped"]  # besides the first leader's
    assert len(trapped) == 1, changes
    (change,) = trapped
    assert change["old"] is not None and change["old"] != change["new"]
    leaders = [m.payload["leader_id"] for m in on("/formation")]
    seen = [x for i, x in enumerate(leaders) if x is not None and (i == 0 or leaders[i - 1] != x)]
    assert seen == [change["old"], change["new"]], (seen, changes)
    after = [m.payload for m in on(f"/vehicle/{change['new']}/state")]
    assert after[-1]["leader"] and after[-1]["vehicle"]["role"] == "leader"


async def test_fig8_hand_over_shows_on_the_dashboard(flown: Any, browser: Any) -> None:
    """The fig8 flight's log replayed into the dashboard, in a real Chromium: the event log
    shows the trapped leader's hand-over, and the map has the whole formation."""
    from playwright.async_api import expect

    from swarm_ctl.view import serialize
    from swarm_ctl.view.dashboard import Dashboard
    from swarm_ctl.view.replay import Replay
    from tests.view.helpers import open_page

    run: Flown = flown("paper/fig8.yaml")
    (change,) = run.metrics["leader_changes"]
    player = Replay.open(run.outcome.log_dir)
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
