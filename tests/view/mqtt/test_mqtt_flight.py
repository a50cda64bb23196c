"""Real flights on the bundled stub, published through a real mosquitto.

The default mission (~15 s at speed 5) checks every message against the schema and
against the flight log, then flies again while the broker is killed and restarted;
fig8's leader hand-over reaching a subscriber is asserted on the fig8 flight of
tests/fly/test_fly_missions.py, which flies with a publisher (one fig8 flight, not two).
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from swarm_ctl.mavlink.geo import MapProjection
from swarm_ctl.mission import load_mission
from swarm_ctl.view.mqtt import Backoff, MqttPublisher
from tests.fly.conftest import ROOT, fly_file, lean
from tests.view.mqtt.broker import Broker, Heard, Listener, validate

DEFAULT = ROOT / "missions" / "line_formation.yaml"
Hooked = list[tuple[str, dict[str, Any]]]


def flight_publisher(broker: Broker, path: Path, hooked: Hooked) -> MqttPublisher:
    return MqttPublisher(
        broker.url(),
        load_mission(path),
        on_connection=lambda kind, fields: hooked.append((kind, fields)),
        backoff=Backoff(0.1, 0.5),
    )


def logged_events(log_dir: Path) -> list[dict[str, Any]]:
    lines = (log_dir / "events.jsonl").read_text().splitlines()
    return [json.loads(line) for line in lines]


async def until(condition: Callable[[], bool], timeout: float = 60.0, what: str = "") -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while not condition():
        if loop.time() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        await asyncio.sleep(0.01)


async def test_a_stub_flight_publishes_what_its_log_says(broker: Broker, tmp_path: Path) -> None:
    path = lean(DEFAULT, tmp_path / "line_formation.yaml")
    mission = load_mission(path)
    hooked: Hooked = []
    pub = flight_publisher(broker, path, hooked)
    async with Listener(broker.url()).running() as sub:
        outcome = await fly_file(path, tmp_path / "log", viewers=[pub])
        await sub.until(lambda: sub.on("/status")[-1].payload["state"] == "done", what="done")
    assert outcome.result.ok, outcome.result.reason
    for message in sub.heard:
        validate(message)
    # every event of events.jsonl, in order, at QoS 1
    logged = logged_events(outcome.log_dir)
    published = [m.payload for m in sub.on("/events")]
    assert [e["kind"] for e in published] == [e["kind"] for e in logged]
    assert [e["t_s"] for e in published] == [round(e["t"], 3) for e in logged]
    assert all(m.qos == 1 for m in sub.on("/events"))
    # states: every vehicle, on the Earth where the mission frame says, leader as in formation
    formation = {m.payload["t_s"]: m.payload for m in sub.on("/formation")}
    home = MapProjection(mission.home.lat, mission.home.lon)
    for vid in mission.vehicle_ids():
        own = [m.payload for m in sub.on(f"/vehicle/{vid}/state")]
        assert len(own) > 20, f"vehicle {vid}: {len(own)} states"
        for s in own:
            _same_place(home, s, mission.home.alt)
            assert s["leader"] == (formation[s["t_s"]]["leader_id"] == vid)
    phases = [m.payload["phase"] for m in sub.on("/formation")]
    assert {"climb", "formation", "land"} <= set(phases)
    assert [m.payload["state"] for m in sub.on("/status")] == ["online", "done"]
    assert [f["state"] for _, f in hooked] == ["connected"]
    stats = pub.stats()
    assert stats["events_published"] == len(logged) and stats["events_dropped"] == 0
    # QoS 0 states: the subscriber heard every one published (loopback loses none); a tick
    # whose predecessor is still in the socket is skipped whole (newest wins, never a
    # queue), which a loaded machine may do now and then, and every skip is counted
    heard_states = sum(len(sub.on(f"/vehicle/{vid}/state")) for vid in mission.vehicle_ids())
    assert heard_states == stats["states_published"]
    n = len(mission.vehicle_ids())
    assert stats["states_dropped"] == n * stats["ticks_dropped"]
    assert stats["ticks_dropped"] <= 0.02 * stats["ticks_published"]


def _same_place(home: MapProjection, state: dict[str, Any], home_alt: float) -> None:
    v, geo = state["vehicle"], state["geo"]
    if v["x_m"] is None or geo["lat_deg"] is None:
        return
    north, east = home.project(geo["lat_deg"], geo["lon_deg"])
    assert abs(east - v["x_m"]) < 0.02 and abs(north - v["y_m"]) < 0.02
    assert abs(geo["alt_amsl_m"] - (home_alt + v["alt_m"])) < 0.002


async def test_the_broker_dies_and_comes_back_mid_flight(broker: Broker, tmp_path: Path) -> None:
    path = lean(DEFAULT, tmp_path / "line_formation.yaml")
    hooked: Hooked = []
    pub = flight_publisher(broker, path, hooked)
    first = Listener(broker.url())
    async with first.running():
        flight = asyncio.create_task(fly_file(path, tmp_path / "log", viewers=[pub]))
        await first.until(lambda: _phase(first.heard) == "formation", 90, "formation")
    broker.kill()
    await until(lambda: [f["state"] for _, f in hooked] == ["connected", "lost"], what="lost")
    await until(lambda: pub.stats()["ticks_dropped"] >= 3, what="ticks dropped while down")
    assert not flight.done()
    await asyncio.to_thread(broker.start)
    second = Listener(broker.url())
    async with second.running():
        await second.until(lambda: second.on("/formation"), 30, "states after the restart")
        outcome = await flight
        await second.until(lambda: _status(second.heard) == "done", what="the final status")
    assert outcome.result.ok, outcome.result.reason
    assert [f["state"] for _, f in hooked] == ["connected", "lost", "reconnected"]
    back = hooked[2][1]
    assert back["outage_s"] > 0 and back["states_dropped"] > 0
    stats = pub.stats()
    assert stats["losses"] == 1 and stats["connections"] == 2
    assert stats["states_dropped"] >= 3 * 5 and stats["ticks_dropped"] >= 3
    # no event was lost: those of the outage waited in the queue (QoS 1 may repeat one)
    assert stats["events_dropped"] == 0 and stats["events_pending"] == 0
    assert stats["events_published"] >= len(logged_events(outcome.log_dir))
    assert {m.payload["kind"] for m in second.on("/events")} >= {"phase"}
    for message in first.heard + second.heard:
        validate(message)


def _phase(heard: list[Heard]) -> str | None:
    formation = [m for m in heard if m.topic.endswith("/formation")]
    return formation[-1].payload["phase"] if formation else None


def _status(heard: list[Heard]) -> str | None:
    status = [m for m in heard if m.topic.endswith("/status")]
    return status[-1].payload["state"] if status else None
