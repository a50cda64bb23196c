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

import numpy as np
import pytest
import yaml
from pymavlink import mavutil

from swarm_ctl.flight.fly import FlyOutcome
from swarm_ctl.flight.operator import OperatorChannel
from swarm_ctl.flight.outcome import Exit
from swarm_ctl.flight.sequence import Flight
from swarm_ctl.record.trajectory import read_trajectory
from swarm_ctl.view.snapshot import SwarmSnapshot
from tests.fly.conftest import ROOT, Recorder, fly_file, lean, next_base
from tests.fly.fault_scenarios import SCENARIOS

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
    scenario = SCENARIOS["follower-killed"]  # docs/fault-table.md's row
    assert scenario.stub_args == ("--kill=4@30",)
    path = lean(DEFAULT, tmp_path / "m.yaml")
    out = await fly_file(path, tmp_path / "log", scenario.speed, list(scenario.stub_args))
    assert out.result.ok, out.result.reason
    assert drops(out) == {4: "silent"}
    assert out.result.leader_changes[0]["new"] == 1 and len(out.result.leader_changes) == 1
    # the formation was rebuilt for the four others and reached
    assert out.result.final_formation_error < 0.2 * D
    assert out.stub_report is not None and out.stub_report["collisions"] == []
    assert_all_down(out, except_ids=(4,))
    # vehicle 4 is still up there somewhere, flying its failsafes: not a success
    assert out.verdict.code is Exit.LOST is scenario.expected
    assert out.verdict.reasons() == "vehicle 4 is silent at the end: not known landed"
    # metrics.json judges the formation by the four still in it, vehicle 4 apart
    metrics = json.loads((tmp_path / "log" / "metrics.json").read_text())
    assert metrics["vehicles_in_formation"] == 4 and metrics["dropped"] == [4]
    assert metrics["final_formation_error"] < 0.2 * D
    assert metrics["time_to_formation"] is not None
    assert metrics["end_states"] == {"1": "landed", "2": "landed", "3": "landed",
                                     "4": "silent", "5": "landed"}  # fmt: skip
    assert metrics["outcome"]["code"] == Exit.LOST and metrics["ok"] is False
    # and the trajectory does not pretend to know where it went
    traj = read_trajectory(tmp_path / "log" / "trajectory.csv")
    v4 = traj.pos[:, list(traj.ids).index(4)]
    after = traj.t > out.result.drops[0].t
    assert after.any() and np.isnan(v4[after]).all()
    assert np.isfinite(v4[traj.t < 25.0]).all()


@pytest.mark.xfail(
    strict=False,  # the contact's closeness varies from run to run: 1.3-1.5 m seen, 2 m needed
    reason=(
        "Known collision, issue-sized (found once outcomes became honest): the leader's "
        "link is cut at 30 s while it flies at 6.4 m/s; it flies on at its last setpoint "
        "for COM_OF_LOSS_T (1 s), then brakes to a loiter, while the controller keeps it "
        "'active' for link_timeout (1.5 s) on its last report moved along our setpoints, "
        "then as an obstacle at a dead-reckoned stop point (flight/predict.py:stop_point). "
        "Vehicles 5 and 2, following it along the approach line, pass within 1.3-1.5 m of "
        "it (stub ground truth; safety radius 2 m). Needs: a silent vehicle treated as an "
        "uncertain obstacle (the whole segment it may be on, grown with time) from its "
        "first missed sample, and the new leader's approach kept clear of it."
    ),
)
async def test_leader_killed_triggers_reelection(tmp_path: Path) -> None:
    scenario = SCENARIOS["leader-killed"]  # docs/fault-table.md's row
    assert scenario.stub_args == ("--kill=1@30",) and scenario.known_failure
    path = lean(DEFAULT, tmp_path / "m.yaml")
    out = await fly_file(path, tmp_path / "log", scenario.speed, list(scenario.stub_args))
    assert out.result.ok, out.result.reason
    assert drops(out) == {1: "silent"}
    changes = out.result.leader_changes
    assert [c["reason"] for c in changes] == ["initial", "broken"]
    assert changes[1]["old"] == 1 and changes[1]["new"] in (2, 3, 4, 5)
    assert out.result.arrived and out.result.final_formation_error < 0.2 * D
    assert_all_down(out, except_ids=(1,))
    assert out.verdict.code is Exit.LOST is scenario.expected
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
    scenario = SCENARIOS["follower-battery"]  # docs/fault-table.md's row (PX4's default 0)
    path = lean(DEFAULT, tmp_path / "m.yaml")
    args = [*scenario.stub_args, f"--param=COM_LOW_BAT_ACT={bat_act}"]
    out = await fly_file(path, tmp_path / "log", scenario.speed, args)
    assert out.result.ok, out.result.reason
    assert list(drops(out)) == [3] and drops(out)[3] in expected
    assert out.stub_report is not None
    v3 = next(v for v in out.stub_report["vehicles"] if v["sysid"] == 3)
    assert any("AUTO.LAND" in e["event"] for e in v3["log"]), v3["log"]
    assert_all_down(out)
    # dropped but landed and disarmed: the flight still succeeded, and says who
    assert out.verdict.code is Exit.OK is scenario.expected, out.verdict.reasons()
    assert f"vehicle 3 left the formation ({drops(out)[3]})" in out.verdict.summary


async def test_vehicle_not_ready_stays_on_the_ground(tmp_path: Path) -> None:
    """A failed battery at boot: the pre-flight check leaves vehicle 3 on the ground (PX4's
    pre-arm bit is clear, the battery empty) and the four others fly the mission."""
    path = lean(DEFAULT, tmp_path / "m.yaml")
    out = await fly_file(path, tmp_path / "log", stub_args=["--battery-fail=3@0"])
    assert out.result.ok, out.result.reason
    assert out.result.preflight is not None and not out.result.not_ready
    assert [v.ready for v in out.result.preflight.verdicts] == [True, True, False, True, True]
    events = [json.loads(x) for x in (tmp_path / "log" / "events.jsonl").read_text().splitlines()]
    refusals = [e for e in events if e["kind"] == "refusal"]
    assert len(refusals) == 1 and refusals[0]["vehicle"] == 3
    # (the stub's one "Battery failure" STATUSTEXT at boot may come before the link is up)
    message = refusals[0]["message"]
    assert message.startswith("vehicle 3: not ready: PX4's pre-arm check fails"), message
    assert message.endswith("; battery 0% below flight.min_battery 80%"), message
    assert out.stub_report is not None
    v3 = next(v for v in out.stub_report["vehicles"] if v["sysid"] == 3)
    assert v3["position"][:2] == pytest.approx(v3["start"], abs=0.01)  # never moved
    assert out.verdict.code is Exit.OK  # the four that flew formed and landed
    assert 3 not in out.result.took_off and 3 not in out.result.end_states


async def test_too_few_vehicles_ready_aborts_before_arming_any(tmp_path: Path) -> None:
    path = lean(DEFAULT, tmp_path / "m.yaml", min_vehicles=5)
    out = await fly_file(path, tmp_path / "log", stub_args=["--battery-fail=3@0"])
    assert not out.result.ok and out.result.not_ready
    assert "only 4 of 5 vehicles ready, mission needs 5" in out.result.reason
    assert "vehicle 3: not ready: PX4's pre-arm check fails" in out.result.reason
    assert out.stub_report is not None
    for v in out.stub_report["vehicles"]:  # nobody was armed, not even for a moment
        assert not v["armed"] and v["mode"] == "AUTO.LOITER", v
        assert not any("armed" in e["event"] for e in v["log"]), v["log"]
    assert out.verdict.code is Exit.NOT_STARTED  # nothing took off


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
            "--no-gcs-link",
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
    assert out.verdict.code is Exit.NOT_STARTED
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
    assert proc.returncode == Exit.ABORTED
    last = err.decode().strip().splitlines()[-1]
    assert last == (
        f"mission line_formation: aborted: stopped by operator (signal) (exit 7, log in {log})"
    )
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
    metrics = json.loads((log / "metrics.json").read_text())
    assert metrics["ok"] is False and metrics["outcome"]["name"] == "aborted"
    assert lines[-1]["kind"] == "outcome" and lines[-1]["code"] == Exit.ABORTED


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
        assert out.verdict.code is Exit.ABORTED
    else:  # held in the air as asked: aborted, and nobody is down yet
        assert out.verdict.code is Exit.NOT_DOWN
        assert {f.code for f in out.verdict.findings} == {Exit.NOT_DOWN, Exit.ABORTED}
    events = [json.loads(x) for x in (tmp_path / "log" / "events.jsonl").read_text().splitlines()]
    (command,) = [e for e in events if e["kind"] == "operator"]
    assert command["action"] == action
    (abort,) = [e for e in events if e["kind"] == "abort"]
    assert abort["action"] == action
    with pytest.raises(ValueError, match="already ending"):
        await channel.command("rtl")
