"""Honest endings, flown through the bundled stub: the exit code and the last line say
what happened, a half-done command is read back or undone, the stub never outlives its
controller, and a stub that dies mid-flight is named as the cause."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from swarm_ctl.flight.outcome import Exit
from swarm_ctl.view.snapshot import SwarmSnapshot
from tests.fly.conftest import ROOT, Recorder, fly_file, lean, next_base, variant
from tests.fly.fault_scenarios import SCENARIOS
from tests.stub.test_exits import gone, wait_gone

DEFAULT = ROOT / "missions" / "line_formation.yaml"
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


def fly_command(path: Path, log: Path, base: int, *extra: str) -> list[str]:
    return [
        sys.executable, "-m", "swarm_ctl.cli", "fly", str(path), "--sitl-speed", "5",
        "--log", str(log), "--base-port", str(base), "--no-live", *extra,
    ]  # fmt: skip


def events(log: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (log / "events.jsonl").read_text().splitlines()]


def last_line(stderr: str) -> str:
    return stderr.strip().splitlines()[-1]


# -- the verdict on the command line --------------------------------------------------


def test_a_flight_that_never_forms_exits_3(tmp_path: Path) -> None:
    """The followers barely move (node gains near zero): the leader arrives, holds,
    everybody lands -- and the flight says it failed at what it was for."""
    weak = {"k_node_hold": 0.01, "k_node_advance": 0.01, "k_node_free": 0.01}
    path = lean(
        variant(DEFAULT, tmp_path / "weak.yaml", gains=weak),
        tmp_path / "m.yaml",
        formation_timeout=5.0,
        hold_time=2.0,
    )
    log = tmp_path / "log"
    proc = subprocess.run(
        fly_command(path, log, next_base(5)), capture_output=True, text=True, env=ENV, timeout=300
    )
    assert proc.returncode == Exit.NOT_FORMED, proc.stderr
    assert last_line(proc.stderr) == (
        "mission line_formation: formation not reached: the formation was not reached at "
        f"the target (exit 3, log in {log})"
    )
    metrics = json.loads((log / "metrics.json").read_text())
    assert metrics["completed"] is True and metrics["ok"] is False
    assert metrics["outcome"]["name"] == "not_formed" and metrics["formed"] is False
    assert set(metrics["end_states"].values()) == {"landed"}  # all down, just not formed
    assert events(log)[-1] == {**events(log)[-1], "kind": "outcome", "code": 3}


async def test_a_vehicle_flown_through_an_obstacle_is_a_collision(tmp_path: Path) -> None:
    """The obstacle fields all but off: the leader flies through a pillar on its way.
    The stub's ground truth has the contact, and the verdict is a collision."""
    weak = {"k_obs1": 0.001, "k_obs2": 0.001, "k_rotation": 0.0, "obstacle_range": 0.5}
    pillar = [{"circle": {"center": [130, 120], "radius": 4}}]
    src = variant(DEFAULT, tmp_path / "pillar.yaml", gains=weak, obstacles=pillar)
    out = await fly_file(lean(src, tmp_path / "m.yaml"), tmp_path / "log")
    assert out.result.ok, out.result.reason  # the sequence itself ran to its end
    assert out.stub_report is not None
    (contact,) = out.stub_report["collisions"]
    assert (contact["kind"], contact["b"]) == ("obstacle", 0)
    assert out.verdict.code is Exit.COLLISION
    assert out.verdict.reasons().startswith(
        f"collision of vehicle {contact['a']} and obstacle 0 at t="
    )
    assert out.metrics["ok"] is False and out.metrics["outcome"]["code"] == Exit.COLLISION


def test_a_fault_for_a_vehicle_the_stub_lacks_is_refused_before_anything_flies(
    tmp_path: Path,
) -> None:
    log = tmp_path / "log"
    proc = subprocess.run(
        fly_command(DEFAULT, log, next_base(5), "--sitl-arg=--kill=9@10"),
        capture_output=True,
        text=True,
        env=ENV,
        timeout=120,
    )
    assert proc.returncode == Exit.NOT_STARTED
    assert f"{DEFAULT}: sitl stub exited at start: sitl-stub: --kill=9@10: no vehicle has " in (
        last_line(proc.stderr)
    )
    assert "(the stub's are 1..5)" in proc.stderr and "Traceback" not in proc.stderr


# -- no half-done command ---------------------------------------------------------------


async def test_an_unacknowledged_mode_change_and_arm_are_read_back_and_used(
    tmp_path: Path,
) -> None:
    """Vehicle 3 carries out OFFBOARD and ARM, but both ACKs are lost (4 tries each).
    Its HEARTBEAT shows it armed in OFFBOARD: it flies with the others, the log says
    why, and it ends landed and disarmed like them. (At 2x: the ACK timeouts are wall
    seconds, and at 5x four of them outlast PX4's 10 s preflight auto-disarm.)"""
    scenario = SCENARIOS["acks-lost"]  # docs/fault-table.md's row
    assert scenario.stub_args == (
        "--drop-ack=3:DO_SET_MODE@0",
        "--drop-ack=3:COMPONENT_ARM_DISARM@0",
    )
    path = lean(DEFAULT, tmp_path / "m.yaml")
    out = await fly_file(path, tmp_path / "log", scenario.speed, list(scenario.stub_args))
    assert out.verdict.code is Exit.OK is scenario.expected, out.verdict.reasons()
    assert 3 in out.result.took_off and out.result.end_states[3] == "landed"
    notes = [e["message"] for e in events(tmp_path / "log") if e["kind"] == "info"]
    assert "vehicle 3: set mode not acknowledged, but it reports OFFBOARD: going on" in notes
    assert "vehicle 3: arm/disarm not acknowledged, but it reports OFFBOARD, armed: going on" in (
        notes
    )
    assert out.stub_report is not None
    v3 = next(v for v in out.stub_report["vehicles"] if v["sysid"] == 3)
    assert not v3["armed"] and v3["position"][2] == pytest.approx(0.0, abs=0.05)
    assert out.stub_report["datagrams"]["acks_dropped_by_fault"] >= 8


# -- the stub and its controller ----------------------------------------------------------


def wait_for_phase(proc: subprocess.Popen[bytes], log: Path, phase: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    path = log / "events.jsonl"
    while f'"phase":"{phase}"' not in (path.read_text() if path.exists() else ""):
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        assert time.monotonic() < deadline, f"phase {phase} never started"
        time.sleep(0.05)  # polling a file another process writes


def test_a_sigkilled_controller_takes_its_stub_along_and_the_report_survives(
    tmp_path: Path,
) -> None:
    log = tmp_path / "log"
    proc = subprocess.Popen(
        fly_command(lean(DEFAULT, tmp_path / "m.yaml"), log, next_base(5)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=ENV,
    )
    try:
        wait_for_phase(proc, log, "formation", 90.0)
        stub_pid = int((log / "stub.pid").read_text())
        assert not gone(stub_pid)
        proc.kill()  # SIGKILL: no handler, no cleanup, nothing of ours runs
        proc.wait(10)
        wait_gone(stub_pid, 5.0)
    finally:
        if proc.poll() is None:
            proc.kill()
    report = json.loads((log / "stub_report.json").read_text())
    assert report["exit"] == "parent died"
    assert [v["sysid"] for v in report["vehicles"]] == [1, 2, 3, 4, 5]
    assert any(v["armed"] for v in report["vehicles"])  # stopped mid-flight, as it was


def test_fly_refuses_ports_something_already_talks_on(tmp_path: Path) -> None:
    """An orphan stub (any simulator left running) sends to the ports the next flight
    would listen on: fly refuses in one line and sends it nothing, never arming it."""
    base = next_base(5)
    orphan_report = tmp_path / "orphan.json"
    orphan = subprocess.Popen(
        [sys.executable, "-m", "sitl_stub", "--vehicles", "5", "--base-port", str(base),
         "--report", str(orphan_report)],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        assert orphan.stdout is not None and b"vehicles up" in orphan.stdout.readline()
        log = tmp_path / "log"
        proc = subprocess.run(
            fly_command(DEFAULT, log, base), capture_output=True, text=True, env=ENV, timeout=120
        )
    finally:
        orphan.send_signal(signal.SIGTERM)
        orphan.wait(20)
    assert proc.returncode == Exit.NOT_STARTED, proc.stderr
    line = last_line(proc.stderr)
    said = re.fullmatch(
        rf"{re.escape(str(DEFAULT))}: UDP port (\d+) already receives MAVLink from "
        r"127\.0\.0\.1:\d+: a simulator or vehicle from an earlier run is still sending "
        r"there \(stop it, or fly on other ports with --base-port\)",
        line,
    )
    assert said is not None, line
    assert base <= int(said.group(1)) < base + 5
    assert "Traceback" not in proc.stderr
    truth = json.loads(orphan_report.read_text())
    assert truth["datagrams"]["in"] == 0  # not a byte was sent to the orphan
    assert not any(v["armed"] for v in truth["vehicles"])
    assert not (log / "stub.pid").exists()  # no stub of ours was started


class KillsTheStub(Recorder):
    """A viewer that, once the swarm is in formation, SIGKILLs the stub (as the OOM
    killer or a crash would) -- the one thing the stub cannot report itself."""

    def __init__(self, log: Path) -> None:
        super().__init__()
        self.log = log
        self.killed = False

    def snapshot(self, snapshot: SwarmSnapshot) -> None:
        super().snapshot(snapshot)
        if not self.killed and snapshot.phase == "formation":
            self.killed = True
            os.kill(int((self.log / "stub.pid").read_text()), signal.SIGKILL)


async def test_a_stub_that_dies_mid_flight_is_named_as_the_cause(tmp_path: Path) -> None:
    log = tmp_path / "log"
    killer = KillsTheStub(log)
    out = await fly_file(lean(DEFAULT, tmp_path / "m.yaml"), log, viewers=[killer])
    assert killer.killed
    assert out.verdict.code is Exit.SIM_DIED
    assert out.verdict.findings[0].text.startswith("sitl stub died mid-flight (exit -9)")
    # the flight ended at once, on the stub's death, not on five silent vehicles
    assert out.result.reason.startswith("sitl stub died mid-flight")
    assert out.result.drops == []
    assert {f.code for f in out.verdict.findings} >= {Exit.SIM_DIED, Exit.LOST, Exit.ABORTED}
    logged = [e for e in events(log) if e["kind"] == "error"]
    assert logged and logged[0]["message"].startswith("sitl stub died mid-flight (exit -9)")
