"""The default mission flown once per test session on the bundled stub, with every kind
of viewer attached: a recorder, and an MQTT publisher to a real mosquitto with a
subscriber on ``#``.

Three test modules judge this one flight (``tests/fly/test_fly_default.py`` the flight
and its log, ``tests/view/test_replay.py`` its replay, ``tests/view/mqtt/
test_mqtt_flight.py`` what reached the subscriber): the same flight flown three times
would only cost the suite another minute.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarm_ctl.flight.fly import FlyOutcome
from swarm_ctl.mission import Mission, load_mission
from swarm_ctl.view.mqtt import Backoff, MqttPublisher
from tests.fly.conftest import ROOT, Recorder, fly_file, lean
from tests.view.mqtt.broker import MOSQUITTO, Broker, Listener

DEFAULT = ROOT / "missions" / "line_formation.yaml"
SPEED = 5.0  # the stub's speed (~15 s of wall time)


@dataclass
class DefaultFlight:
    """The flight, what its viewers got, and where its log is."""

    path: Path
    mission: Mission
    outcome: FlyOutcome
    recorder: Recorder
    publisher: MqttPublisher | None  # None without mosquitto
    listener: Listener | None
    hooked: list[tuple[str, dict[str, Any]]] = field(default_factory=list)

    @property
    def log_dir(self) -> Path:
        return self.outcome.log_dir


def fly_default(tmp: Path) -> DefaultFlight:
    """Fly it (with MQTT when this machine has mosquitto)."""
    path = lean(DEFAULT, tmp / "line_formation.yaml")
    return asyncio.run(_fly(path, load_mission(path), tmp))


async def _fly(path: Path, mission: Mission, tmp: Path) -> DefaultFlight:
    recorder = Recorder()
    if not Path(MOSQUITTO).exists():
        outcome = await fly_file(path, tmp / "log", speed=SPEED, viewers=[recorder])
        return DefaultFlight(path, mission, outcome, recorder, None, None)
    broker = Broker(tmp / "broker")
    await asyncio.to_thread(broker.start)
    try:
        hooked: list[tuple[str, dict[str, Any]]] = []
        pub = MqttPublisher(
            broker.url(),
            mission,
            on_connection=lambda kind, fields: hooked.append((kind, fields)),
            backoff=Backoff(0.1, 0.5),
        )
        listener = Listener(broker.url())
        async with listener.running() as sub:
            outcome = await fly_file(path, tmp / "log", speed=SPEED, viewers=[recorder, pub])
            await sub.until(lambda: _done(sub), what="the final status")
        return DefaultFlight(path, mission, outcome, recorder, pub, listener, hooked)
    finally:
        broker.kill()


def _done(sub: Listener) -> bool:
    status = sub.on("/status")
    return bool(status) and status[-1].payload["state"] == "done"
