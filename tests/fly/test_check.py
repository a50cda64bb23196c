"""``swarm-ctl check`` and fly's pre-flight refusal, end to end through the stub over UDP.

Each test runs the real command line (exit code, table and reasons as the operator sees
them) and then proves from the stub's ground truth and from the check's own tlog that
nothing was armed, no mode changed, and nothing but the GCS heartbeat, parameter reads
and message requests ever left the ground station.
"""

from __future__ import annotations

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

from swarm_ctl.cli import EXIT_NOT_READY
from swarm_ctl.flight.outcome import Exit
from tests.fly.conftest import ROOT, assert_only_questions, lean, next_base, sent_by_us, variant

DEFAULT = ROOT / "missions" / "line_formation.yaml"
#: What the stub's vehicles report at boot and must still report after a check.
BOOT_MODE = "AUTO.LOITER"


def swarm_ctl(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    """The command line, as a user runs it."""
    return subprocess.run(
        [sys.executable, "-m", "swarm_ctl.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        check=False,
    )


def check(mission: Path, log: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    """``swarm-ctl check`` on the bundled stub, on free ports."""
    base = str(next_base(5))
    return swarm_ctl("check", str(mission), "--log", str(log), "--base-port", base, *extra)


def rows(stdout: str) -> dict[int, str]:
    """The table's rows by vehicle id (the lines that start with a number)."""
    out = {}
    for line in stdout.splitlines():
        first = line.split(" ", 1)[0]
        if first.isdigit():
            out[int(first)] = line
    return out


def assert_untouched(truth: dict[str, Any], killed: tuple[int, ...] = ()) -> None:
    """The stub's ground truth: no vehicle armed or changed mode, ever (the ``killed``
    ones log their link's death too)."""
    for v in truth["vehicles"]:
        assert not v["armed"] and v["mode"] == BOOT_MODE, v
        faults = ["link killed"] if v["sysid"] in killed else []
        assert [e["event"] for e in v["log"]] == [f"boot {BOOT_MODE}", *faults], v["log"]


def listed(src: Path, dst: Path, starts: list[tuple[float, float]], **flight: Any) -> Path:
    """``src`` with an explicit vehicle list at ``starts`` and extra flight settings."""
    data = yaml.safe_load(src.read_text())
    data["vehicles"] = {"list": [{"id": k + 1, "start": list(p)} for k, p in enumerate(starts)]}
    data["flight"] = {**data.get("flight", {}), **flight}
    dst.write_text(yaml.safe_dump(data, sort_keys=False))
    return dst


def test_all_ready_exits_0_with_the_table_and_touches_nothing(tmp_path: Path) -> None:
    """The default mission on a healthy stub: five READY rows, exit 0. Its PX4 parameter
    differs on the vehicles: shown as what fly will set, not set by the check."""
    mission = variant(DEFAULT, tmp_path / "m.yaml", flight={"px4_params": {"MPC_XY_VEL_MAX": 9.5}})
    log = tmp_path / "log"
    run = check(mission, log, "--sitl-speed", "5")
    assert run.returncode == 0, run.stderr
    table = rows(run.stdout)
    assert sorted(table) == [1, 2, 3, 4, 5]
    assert all(line.endswith("  READY") for line in table.values()), run.stdout
    assert "1/1 PX4" in table[1] and "3D, 12 sat" in table[1] and "100%" in table[1]
    assert "vehicles 1, 2, 3, 4, 5: MPC_XY_VEL_MAX will be set: now 12 → 9.5" in run.stdout
    assert "mission line_formation: READY, 5 of 5 vehicles ready" in run.stdout
    verdicts = json.loads((log / "check.json").read_text())
    assert verdicts["ready"] and [v["vehicle"] for v in verdicts["vehicles"]] == [1, 2, 3, 4, 5]
    events = [json.loads(x) for x in (log / "events.jsonl").read_text().splitlines()]
    assert [(e["kind"], e["vehicle"], e["ready"]) for e in events] == [
        ("preflight", vid, True) for vid in (1, 2, 3, 4, 5)
    ]
    assert_untouched(json.loads((log / "stub_report.json").read_text()))
    assert_only_questions(log / "flight.tlog")
    reads = [m for m in sent_by_us(log / "flight.tlog") if m.get_type() == "PARAM_REQUEST_READ"]
    assert {m.param_id for m in reads} == {"MPC_XY_VEL_MAX", "MPC_ACC_HOR_MAX"}


def test_low_battery_is_not_ready_and_a_start_outside_the_geofence_no_mission(
    tmp_path: Path,
) -> None:
    """Vehicle 3 boots with 30 % (the mission wants 80 %): NOT READY with its reason, the
    rest READY, exit 3. A start outside the fence is the mission's own contradiction:
    refused when the file is read (exit 2, one line), before any vehicle is asked."""
    starts = [(0.0, 0.0), (10.0, 0.0), (20.0, 0.0), (30.0, 0.0), (-5.0, 0.0)]
    fence = [[-10.0, -10.0], [300.0, -10.0], [300.0, 200.0], [-10.0, 200.0]]
    mission = listed(DEFAULT, tmp_path / "m.yaml", starts, geofence={"polygon": fence})
    log = tmp_path / "log"
    run = check(mission, log, "--sitl-speed", "5", "--sitl-arg=--battery-charge=3=0.3")
    assert run.returncode == EXIT_NOT_READY, run.stderr
    table = rows(run.stdout)
    for vid in (1, 2, 4, 5):
        assert table[vid].endswith("  READY"), table[vid]
    assert table[3].endswith("NOT READY: battery 30% below flight.min_battery 80%")
    assert "mission line_formation: NOT READY, 4 of 5 vehicles ready" in run.stderr
    assert_untouched(json.loads((log / "stub_report.json").read_text()))
    assert_only_questions(log / "flight.tlog")
    starts[4] = (-20.0, 0.0)
    outside = listed(DEFAULT, tmp_path / "out.yaml", starts, geofence={"polygon": fence})
    run = check(outside, tmp_path / "log2")
    assert run.returncode == Exit.BAD_INPUT and "Traceback" not in run.stderr
    assert run.stderr.strip().splitlines() == [
        f"{outside}: vehicles.list[4].start: vehicle 5 starts outside flight.geofence.polygon"
    ]
    assert not (tmp_path / "log2").exists()


def test_real_links_a_missing_vehicle_and_one_standing_elsewhere(tmp_path: Path) -> None:
    """With links the check talks to whatever answers there: a stub of two vehicles, at
    its own start positions, and a mission of three. Vehicle 2 stands 20 m from where the
    mission starts it; vehicle 3 has nobody on its link."""
    base = next_base(3)
    stub_mission = listed(DEFAULT, tmp_path / "stub.yaml", [(0.0, 0.0), (10.0, 0.0)])
    report = tmp_path / "stub_report.json"
    stub = subprocess.Popen(
        [sys.executable, "-m", "sitl_stub", "--mission", str(stub_mission), "--base-port",
         str(base), "--report", str(report)],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        assert stub.stdout is not None and b"vehicles up" in stub.stdout.readline()
        data = yaml.safe_load(DEFAULT.read_text())
        data["vehicles"] = {
            "list": [
                {"id": k + 1, "start": list(start), "link": f"udpin://0.0.0.0:{base + k}"}
                for k, start in enumerate([(0.0, 0.0), (10.0, 20.0), (20.0, 0.0)])
            ]
        }
        data["flight"]["connect_timeout"] = 3.0
        mission = tmp_path / "linked.yaml"
        mission.write_text(yaml.safe_dump(data))
        run = swarm_ctl("check", str(mission), "--log", str(tmp_path / "log"))
    finally:
        stub.terminate()
        stub.wait(10)
    assert run.returncode == EXIT_NOT_READY, run.stderr
    table = rows(run.stdout)
    assert table[1].endswith("  READY"), table[1]
    assert table[2].endswith(
        "NOT READY: stands at (10.0, 0.0), 20.0 m from its start (10, 20); "
        "flight.start_tolerance is 5 m"
    )
    assert table[3].endswith(
        f"NOT READY: no heartbeat on link udpin://0.0.0.0:{base + 2} within 3 s"
    )
    assert "silent" in table[3]
    assert_untouched(json.loads(report.read_text()))
    assert_only_questions(tmp_path / "log" / "flight.tlog")


def test_fly_refuses_a_swarm_not_ready_before_arming_anything(tmp_path: Path) -> None:
    """min_vehicles 5 and vehicle 3 at 30 %: fly prints the table and one line, exits 9,
    and nothing was armed, switched or streamed to. The parameter the mission sets
    (different on the vehicles) is no reason to refuse: fly would set it after the check."""
    mission = lean(DEFAULT, tmp_path / "m.yaml", min_vehicles=5, px4_params={"MPC_XY_VEL_MAX": 9.5})
    log = tmp_path / "log"
    args = ["fly", str(mission), "--log", str(log), "--base-port", str(next_base(5))]
    run = swarm_ctl(*args, "--sitl-speed", "5", "--sitl-arg=--battery-charge=3=0.3", "--no-live")
    assert run.returncode == Exit.NOT_STARTED, run.stderr
    assert "Traceback" not in run.stderr
    table = rows(run.stderr)
    assert [vid for vid, line in table.items() if line.endswith("  READY")] == [1, 2, 4, 5]
    assert table[3].endswith("NOT READY: battery 30% below flight.min_battery 80%")
    assert (
        "mission line_formation: not started: only 4 of 5 vehicles ready, "
        "mission needs 5: vehicle 3: not ready: battery 30% below flight.min_battery 80%"
    ) in run.stderr
    assert_untouched(json.loads((log / "stub_report.json").read_text()))
    assert_only_questions(log / "flight.tlog", "TIMESYNC")  # fly's swarm pings, harmlessly
    events = [json.loads(x) for x in (log / "events.jsonl").read_text().splitlines()]
    checked = {e["vehicle"]: e for e in events if e["kind"] == "preflight"}
    assert [vid for vid, e in checked.items() if e["ready"]] == [1, 2, 4, 5]
    assert checked[1]["notes"] == ["MPC_XY_VEL_MAX will be set: now 12 → 9.5"]


@pytest.mark.parametrize("command", ["check", "fly"])
def test_ctrl_c_during_the_check_stops_at_once(tmp_path: Path, command: str) -> None:
    """Vehicle 3 is silent, so the check would wait connect_timeout (30 s at real time)
    for it: Ctrl-C must end ``check`` and ``fly`` within seconds, with nothing armed and
    the stub stopped in order (its report written)."""
    log = tmp_path / "log"
    base = str(next_base(5))
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarm_ctl.cli", command, str(lean(DEFAULT, tmp_path / "m.yaml")),
         "--log", str(log), "--base-port", base, "--sitl-arg=--kill=3@0",
         *(["--no-live"] if command == "fly" else [])],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    tlog = log / "flight.tlog"
    deadline = time.monotonic() + 60
    while not (tlog.exists() and tlog.stat().st_size > 0):  # vehicles heard: checking
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        assert time.monotonic() < deadline, "the check never started"
        time.sleep(0.05)  # polling a file another process writes
    sent = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert time.monotonic() - sent < 10.0  # not the 30 s the check would have waited
    stopped = 1 if command == "check" else Exit.NOT_STARTED  # fly: nothing took off
    assert proc.returncode == stopped and b"stopped by operator" in err, err
    assert b"Traceback" not in err
    assert_untouched(json.loads((log / "stub_report.json").read_text()), killed=(3,))
