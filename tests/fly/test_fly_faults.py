"""Every supervision path, flown through the bundled stub with its fault injection."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from pymavlink import mavutil

from swarm_ctl.flight.fly import FlyOutcome
from swarm_ctl.flight.operator import OperatorChannel
from swarm_ctl.flight.sequence import Flight
from swarm_ctl.view.snapshot import SwarmSnapshot
from tests.fly.conftest import ROOT, Recorder, fly_file, lean, next_base

DEFAULT = ROOT / "missions" / "line_formation.yaml"
D = 10.0  # the default mission's spacing


def drops(outcome: FlyOutcome) -> dict[int, str]:
    return {d.vehicle_id: d.reason for d in outcome.result.drops}


def assert_all_down(outcome: FlyOutcome, except_ids: tuple[int, ...] = ()) -> None:
    assert outcome.stub_report is not None
    for v in outcome.stub_report["vehicles"]:
        if v["sysid"] in except_ids:
            continue
        assert not v["armed"] and v["position"][2] == pytest.approx(0.0, abs=0.05), v


async def test_follower_killed_mid_flight(tmp_path: Path) -> None:
    path = lean(DEFAULT, tmp_path / "m.yaml")
    out = await fly_file(path, tmp_path / "log", stub_args=["--kill=4@30"])
    assert out.result.ok, out.result.reason
    assert drops(out) == {4: "silent"}
    assert out.result.leader_changes[0]["new"] == 1 and len(out.result.leader_changes) == 1
    # the formation was rebuilt for the four others and reached
    assert out.result.final_formation_error < 0.2 * D
    assert out.stub_report is not None and out.stub_report["collisions"] == []
    assert_all_down(out, except_ids=(4,))


async def test_leader_killed_triggers_reelection(tmp_path: Path) -> None:
    path = lean(DEFAULT, tmp_path / "m.yaml")
    out = await fly_file(path, tmp_path / "log", stub_args=["--kill=1@30"])
    assert out.result.ok, out.result.reason
    assert drops(out) == {1: "silent"}
    changes = out.result.leader_changes
    assert [c["reason"] for c in changes] == ["initial", "broken"]
    assert changes[1]["old"] == 1 and changes[1]["new"] in (2, 3, 4, 5)
    assert out.result.arrived and out.result.final_formation_error < 0.2 * D
    assert_all_down(out, except_ids=(1,))
    events = (tmp_path / "log" / "events.jsonl").read_text()
    assert '"kind":"leader_change"' in events and '"reason":"broken"' in events


@pytest.mark.parametrize(
    ("bat_act", "expected"),
    [
        (0, ("battery critical",)),
        (2, ("failsafe", "not offboard (now AUTO.LOITER)", "battery critical")),
    ],
    ids=["px4-warns-only", "px4-lands-it"],
)
async def test_battery_failure_in_flight(
    tmp_path: Path, bat_act: int, expected: tuple[str, ...]
) -> None:
    """COM_LOW_BAT_ACT = 0 (PX4's default) only warns: we drop the vehicle and land it.
    With a PX4 battery failsafe configured, PX4 takes it (Hold for COM_FAIL_ACT_T, so a
    pilot could take over, then Land) and we let go -- or, when the critical
    BATTERY_STATUS reaches us before the 1 Hz HEARTBEAT with the new mode (as it can
    with real PX4 too), we command the landing ourselves first. Either way the vehicle
    must end in AUTO.LAND and on the ground."""
    path = lean(DEFAULT, tmp_path / "m.yaml")
    args = ["--battery-fail=3@30", f"--param=COM_LOW_BAT_ACT={bat_act}"]
    out = await fly_file(path, tmp_path / "log", stub_args=args)
    assert out.result.ok, out.result.reason
    assert list(drops(out)) == [3] and drops(out)[3] in expected
    assert out.stub_report is not None
    v3 = next(v for v in out.stub_report["vehicles"] if v["sysid"] == 3)
    assert any("AUTO.LAND" in e["event"] for e in v3["log"]), v3["log"]
    assert_all_down(out)


async def test_vehicle_refusing_to_arm_stays_on_the_ground(tmp_path: Path) -> None:
    path = lean(DEFAULT, tmp_path / "m.yaml")
    out = await fly_file(path, tmp_path / "log", stub_args=["--battery-fail=3@0"])
    assert out.result.ok, out.result.reason
    events = [json.loads(x) for x in (tmp_path / "log" / "events.jsonl").read_text().splitlines()]
    refusals = [e for e in events if e["kind"] == "refusal"]
    assert len(refusals) == 1 and refusals[0]["vehicle"] == 3
    assert "Arming denied" in refusals[0]["message"]
    assert out.stub_report is not None
    v3 = next(v for v in out.stub_report["vehicles"] if v["sysid"] == 3)
    assert v3["position"][:2] == pytest.approx(v3["start"], abs=0.01)  # never moved


async def test_too_few_vehicles_aborts_before_takeoff(tmp_path: Path) -> None:
    path = lean(DEFAULT, tmp_path / "m.yaml", min_vehicles=5)
    out = await fly_file(path, tmp_path / "log", stub_args=["--battery-fail=3@0"])
    assert not out.result.ok
    assert "only 4 of 5 vehicles armed, mission needs 5" in out.result.reason
    assert "Arming denied" in out.result.reason
    assert_all_down(out)  # the four that armed were landed/disarmed again


def _stub(n: int, base: int, tmp: Path, name: str) -> subprocess.Popen[bytes]:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl_stub",
            "--vehicles",
            str(n),
            "--base-port",
            str(base),
            "--rates",
            "light",
        ],
        stdout=subprocess.PIPE,
        stderr=open(tmp / f"{name}.err", "wb"),  # noqa: SIM115
    )
    assert proc.stdout is not None
    assert b"vehicles up" in proc.stdout.readline()
    return proc


def _linked_mission(tmp: Path, base: int, ids: list[int], ports: list[int]) -> Path:
    data = yaml.safe_load(DEFAULT.read_text())
    data["vehicles"] = {
        "list": [
            {"id": vid, "start": [10.0 * k, 0.0], "link": f"udpin://0.0.0.0:{port}"}
            for k, (vid, port) in enumerate(zip(ids, ports, strict=True))
        ]
    }
    data["flight"] = {**data["flight"], "connect_timeout": 8.0}
    path = tmp / "linked.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


async def test_wrong_system_id_is_refused_before_takeoff(tmp_path: Path) -> None:
    base = next_base(2)
    stub = _stub(2, base, tmp_path, "stub")  # system ids 1 and 2
    try:
        path = _linked_mission(tmp_path, base, [1, 5], [base, base + 1])
        out = await fly_file(path, tmp_path / "log")
    finally:
        stub.terminate()
        stub.wait(10)
    assert not out.result.ok and str(out.result.phase) == "abort"
    assert f"link udpin://0.0.0.0:{base + 1} answers with system id 2, expected 5" in (
        out.result.reason
    )
    assert not any(out.result.leader_changes)


async def test_duplicate_system_id_is_refused(tmp_path: Path) -> None:
    base = next_base(2)
    a = _stub(1, base, tmp_path, "a")  # both are system id 1
    b = _stub(1, base + 1, tmp_path, "b")
    try:
        path = _linked_mission(tmp_path, base, [1, 2], [base, base + 1])
        out = await fly_file(path, tmp_path / "log")
    finally:
        for p in (a, b):
            p.terminate()
            p.wait(10)
    assert not out.result.ok
    assert "system id 1 is heard on link" in out.result.reason
    assert "duplicate system id" in out.result.reason


def test_ctrl_c_mid_flight_lands_everyone_and_keeps_the_log(tmp_path: Path) -> None:
    path = lean(DEFAULT, tmp_path / "m.yaml")
    log = tmp_path / "log"
    base = next_base(5)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "swarm_ctl.cli",
            "fly",
            str(path),
            "--sitl-speed",
            "5",
            "--log",
            str(log),
            "--base-port",
            str(base),
            "--no-live",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    events = log / "events.jsonl"
    deadline = time.monotonic() + 60
    while '"phase":"formation"' not in (events.read_text() if events.exists() else ""):
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        assert time.monotonic() < deadline, "formation phase never started"
        time.sleep(0.05)  # polling a file another process writes
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1
    assert b"aborted in phase abort: stopped by operator" in err
    assert b"Traceback" not in err
    lines = [json.loads(x) for x in events.read_text().splitlines()]
    abort = [e for e in lines if e["kind"] == "abort"]
    assert abort and abort[0]["action"] == "land"
    truth = json.loads((log / "stub_report.json").read_text())
    for v in truth["vehicles"]:
        # landed and disarmed: PX4 returns to the last armable mode chosen, OFFBOARD
        assert not v["armed"] and v["mode"] == "OFFBOARD"
        assert v["position"][2] == pytest.approx(0.0, abs=0.05)
    mlog = mavutil.mavlink_connection(str(log / "flight.tlog"))
    lands = 0
    while (msg := mlog.recv_match(type="COMMAND_LONG")) is not None:
        lands += msg.command == 21
    assert lands >= 5
    assert json.loads((log / "metrics.json").read_text())["ok"] is False


async def test_a_controller_stall_is_not_mistaken_for_silent_vehicles(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The controller itself stalls (a GC pause, a slow tick) for longer than the link
    timeout, though not for PX4's offboard timeout (raised here, as a user flying over
    a slow link would): nobody may be dropped. The late tick must read the telemetry
    waiting in the sockets before it judges silence."""
    path = lean(DEFAULT, tmp_path / "m.yaml", px4_params={"COM_OF_LOSS_T": 4.0})
    stall = 2.5  # vehicle s: past the 1.5 s link timeout, under COM_OF_LOSS_T
    stalled: list[float] = []
    tick = Flight._formation_tick

    def stalling_tick(self: Flight, t: float, *args: Any) -> None:
        if not stalled and t > 20.0:
            stalled.append(t)
            time.sleep(self.clock.wall(stall))  # the stall itself, injected
        tick(self, t, *args)

    monkeypatch.setattr(Flight, "_formation_tick", stalling_tick)
    out = await fly_file(path, tmp_path / "log", speed=4.0)
    assert stalled
    assert out.result.ok, out.result.reason
    assert drops(out) == {}
    assert out.result.worst_tick_lag >= stall - 1 / 20  # the next tick ran that late
    assert_all_down(out)


class CommandsInFormation(Recorder):
    """A viewer that, like an operator at the dashboard, commands ``action`` once the
    swarm is in formation, and keeps the flight's answer."""

    def __init__(self, channel: OperatorChannel, action: str) -> None:
        super().__init__()
        self.channel, self.action = channel, action
        self.answers: list[str] = []
        self.task: asyncio.Task[str] | None = None

    def snapshot(self, snapshot: SwarmSnapshot) -> None:
        super().snapshot(snapshot)
        if self.task is None and snapshot.phase == "formation":
            self.task = asyncio.get_running_loop().create_task(self.channel.command(self.action))
            self.task.add_done_callback(lambda t: self.answers.append(t.result()))


#: the mode each vehicle ends in: after landing and disarming PX4 returns to the last mode
#: the user chose that allows arming (the controller's OFFBOARD); a hold stays in Hold
@pytest.mark.parametrize(("action", "mode"), [("land", "OFFBOARD"), ("hold", "AUTO.LOITER")])
async def test_operator_command_ends_the_flight_with_every_vehicle_in_it(
    tmp_path: Path, action: str, mode: str
) -> None:
    """Land all (or hold all) from a viewer: every stub vehicle goes there, the flight
    says who ended it and does not report success, and the log has the command."""
    channel = OperatorChannel()
    viewer = CommandsInFormation(channel, action)
    path = lean(DEFAULT, tmp_path / "m.yaml")
    out = await fly_file(path, tmp_path / "log", viewers=[viewer], operator=channel)
    assert viewer.answers == [f"{action} all: every flying vehicle goes to {action}"]
    assert not out.result.ok and out.result.reason == f"operator: {action} all"
    assert out.stub_report is not None
    for v in out.stub_report["vehicles"]:
        assert v["mode"] == mode, v
    if action == "land":
        assert_all_down(out)
    events = [json.loads(x) for x in (tmp_path / "log" / "events.jsonl").read_text().splitlines()]
    (command,) = [e for e in events if e["kind"] == "operator"]
    assert command["action"] == action
    (abort,) = [e for e in events if e["kind"] == "abort"]
    assert abort["action"] == action
    with pytest.raises(ValueError, match="already ending"):
        await channel.command("rtl")
