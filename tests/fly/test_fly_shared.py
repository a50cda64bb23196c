"""Missions whose vehicles share links, flown end to end through the bundled stub.

``fly --sitl stub`` wires the stub to the mission's links: every vehicle sending to one
port (``vehicles.link``, the stub's ``--shared-port``), or PX4 SITL's own ports, where
the instances from 9 on all send to base + 9 (14549 at PX4's base, ``--px4-ports``).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from jsonschema import Draft202012Validator
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.flight.fly import FlyOutcome
from swarm_ctl.mavlink.swarm import STRANGER_REPORT_PERIOD
from swarm_ctl.mission import load_mission
from swarm_ctl.view import serialize
from tests.fly.conftest import LEAN_RATES, ROOT, fly_file, lean, next_base, variant
from tests.mavlink.conftest import ScriptedPeer, open_peer, px4_heartbeat

DEFAULT = ROOT / "missions" / "line_formation.yaml"
INTRUDER = 42  # a system id the shared link carries that the mission does not name


def events(log: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (log / "events.jsonl").read_text().splitlines()]


async def _intrude(peer: ScriptedPeer, port: int, log: Path) -> None:
    """A PX4-looking system 42 on the shared port: HEARTBEAT and a position, 20 Hz, from
    the moment the flight has opened its log (fly's port probe before it would refuse a
    port somebody already sends to, which is another test's business)."""
    addr = ("127.0.0.1", port)
    while not (log / "flight.tlog").exists():
        await asyncio.sleep(0.05)  # the flight runs in this event loop: nothing to await
    while True:
        peer.send(px4_heartbeat(), addr)
        peer.send(mavlink2.MAVLink_local_position_ned_message(0, 50.0, 50.0, -9.0, 0, 0, 0), addr)
        await asyncio.sleep(0.05)


async def _fly_with_intruder(path: Path, log: Path, port: int) -> tuple[FlyOutcome, ScriptedPeer]:
    intruder = await open_peer(system_id=INTRUDER)
    task = asyncio.create_task(_intrude(intruder, port, log))
    try:
        outcome = await fly_file(path, log, speed=5.0, sitl="stub")
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        assert intruder.transport is not None
        intruder.transport.close()
    return outcome, intruder


@pytest.fixture(scope="module")
def shared_flight(tmp_path_factory: pytest.TempPathFactory) -> tuple[FlyOutcome, Path, Any, int]:
    """The default mission with every vehicle on one udpin port, and an intruder there."""
    tmp = tmp_path_factory.mktemp("shared")
    port = next_base(1)
    path = lean(DEFAULT, tmp / "shared.yaml")
    data = path.read_text().replace(
        "vehicles:\n", f"vehicles:\n  link: udpin://127.0.0.1:{port}\n", 1
    )
    path.write_text(data)
    assert set(load_mission(path).links()) == {f"udpin://127.0.0.1:{port}"}
    outcome, intruder = asyncio.run(_fly_with_intruder(path, tmp / "log", port))
    return outcome, tmp / "log", intruder, port


def test_five_vehicles_on_one_port_fly_the_mission(shared_flight: tuple) -> None:
    """Formed at the target, landed, disarmed, nobody dropped, no collision."""
    outcome, log, _, port = shared_flight
    r = outcome.result
    assert r.ok, r.reason
    assert str(r.phase) == "done" and r.arrived and not r.drops
    hold = [e for e in events(log) if e["kind"] == "phase" and e["phase"] == "hold"]
    assert hold and hold[0]["formed"] is True
    truth = outcome.stub_report
    assert truth is not None and truth["collisions"] == []
    assert [v["sysid"] for v in truth["vehicles"]] == [1, 2, 3, 4, 5]
    for v in truth["vehicles"]:
        assert v["target_port"] == port and v["partner"][1] == port  # one port both ways
        assert not v["armed"] and v["mode"] == "OFFBOARD", v  # PX4: the last armable mode
        assert v["position"][2] == pytest.approx(0.0, abs=0.05)


def test_the_intruder_is_reported_and_never_flown(shared_flight: tuple) -> None:
    """System 42 gets one ``unknown_system`` event when first heard and then at most
    one a period, never one per datagram; it never hears anything from the
    controller, and its telemetry is in the tlog (every packet in) but in no row."""
    outcome, log, intruder, port = shared_flight
    unknown = [e for e in events(log) if e["kind"] == "unknown_system"]
    assert unknown and {e["system_id"] for e in unknown} == {INTRUDER}
    assert [e["first"] for e in unknown] == [True] + [False] * (len(unknown) - 1)
    assert unknown[0]["link"] == f"udpin://127.0.0.1:{port}"
    assert len(unknown) <= 1 + outcome.result.t_end / STRANGER_REPORT_PERIOD
    assert unknown[-1]["messages"] > 10 * len(unknown)  # far fewer events than datagrams
    assert intruder.received.empty() and intruder.addr is None  # nothing was ever sent to it
    validator = Draft202012Validator(serialize.schema("event"))
    for e in unknown:  # what a dashboard or MQTT subscriber gets: the schema's event
        fields = {k: v for k, v in e.items() if k not in ("t", "wall", "kind")}
        validator.validate(serialize.event("unknown_system", e["t"], fields))
    mlog = mavutil.mavlink_connection(str(log / "flight.tlog"))
    from_intruder = 0
    setpoint_targets: set[int] = set()
    while (msg := mlog.recv_match()) is not None:
        from_intruder += msg.get_srcSystem() == INTRUDER
        if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            setpoint_targets.add(msg.target_system)
        assert getattr(msg, "target_system", 0) != INTRUDER
    assert from_intruder > 100
    assert setpoint_targets == {1, 2, 3, 4, 5}  # each vehicle's setpoints name it


def _on_px4_ports(src: Path, dst: Path, base: int) -> Path:
    """Mission ``src`` with its vehicles listed on PX4 SITL's ports from ``base``
    (vehicle i on base + min(i, 9)), at the start positions ``src`` gives them."""
    starts = load_mission(src).start_positions()
    data = yaml.safe_load(src.read_text())
    data["vehicles"] = {
        "list": [
            {
                "id": i + 1,
                "start": [float(x), float(y)],
                "link": f"udpin://127.0.0.1:{base + min(i, 9)}",
            }
            for i, (x, y) in enumerate(starts)
        ]
    }
    dst.write_text(yaml.safe_dump(data, sort_keys=False))
    return dst


async def test_twelve_vehicles_on_px4_sitl_ports(tmp_path: Path) -> None:
    """PX4 SITL's scheme: vehicles 1..9 each on their own port, 10, 11 and 12 (instances
    9, 10, 11) all on base + 9. The mission flies to the end with nobody dropped."""
    base = next_base(10)
    src = variant(
        DEFAULT,
        tmp_path / "twelve_count.yaml",
        vehicles={
            "count": 12,
            "start_region": {"x": [0, 50], "y": [0, 50], "seed": 7, "min_spacing": 8},
        },
        target={"position": [110, 60]},
        flight={"telemetry_rates": LEAN_RATES, "formation_timeout": 30.0, "hold_time": 2.0},
    )
    path = _on_px4_ports(src, tmp_path / "twelve.yaml", base)
    assert len(set(load_mission(path).links())) == 10
    outcome = await fly_file(path, tmp_path / "log", speed=5.0, sitl="stub")
    r = outcome.result
    assert r.ok, r.reason
    assert str(r.phase) == "done" and not r.drops
    truth = outcome.stub_report
    assert truth is not None and truth["collisions"] == []
    ports = [v["target_port"] for v in truth["vehicles"]]
    assert ports == [base + i for i in range(9)] + [base + 9] * 3
    assert [v["partner"][1] for v in truth["vehicles"]] == ports  # answered on its port
    assert all(not v["armed"] for v in truth["vehicles"])
    assert not [e for e in events(tmp_path / "log") if e["kind"] == "unknown_system"]
    ends = np.array([v["position"][:2] for v in truth["vehicles"]])
    assert np.linalg.norm(ends - [110, 60], axis=1).max() < 12 * 10.0
