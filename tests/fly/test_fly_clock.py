"""Vehicles whose clock runs faster than the wall, flown over the mission's own links.

A separately started ``sitl-stub --speed S`` is to the controller what PX4 SITL with
PX4_SIM_SPEED_FACTOR is: vehicles whose time runs S times the wall and which say so
only through their timestamps. The controller must find S before arming and fly in the
vehicles' time (20 control ticks a second of theirs, not of the wall), refuse vehicles
whose clocks disagree or miss a named speed, and follow a rate that changes in flight.
The judges are the stubs' ground truth and the vehicles' own stamps in the tlog, not
the controller's clock.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from sitl_stub.mission_file import load as load_stub_mission
from sitl_stub.server import Stub, StubConfig
from swarm_ctl.control import Controller
from swarm_ctl.flight.embedded_stub import resolved_mission
from swarm_ctl.flight.fly import FlyOptions, FlyOutcome, fly
from swarm_ctl.mission import load_mission
from swarm_ctl.view.replay_log import read_log
from tests.fly.conftest import (
    LEAN_RATES,
    ROOT,
    assert_ticks_in_vehicle_time,
    logged,
    next_base,
    own_rate,
    phase_wall,
    setpoints_per_vehicle_second,
)

DEFAULT = ROOT / "missions" / "line_formation.yaml"
CONTROL_RATE = 20.0  # the default mission's flight.control_rate


def linked_mission(tmp: Path, base: int, n: int = 5, **flight: Any) -> Path:
    """The default mission's first ``n`` vehicles at their usual starts, vehicle k on
    its own link ``udpin://0.0.0.0:base+k`` (we listen, the stub sends)."""
    data = yaml.safe_load(DEFAULT.read_text())
    starts = load_mission(DEFAULT).start_positions()[:n]
    data["vehicles"] = {
        "list": [
            {"id": k + 1, "start": [float(x), float(y)], "link": f"udpin://0.0.0.0:{base + k}"}
            for k, (x, y) in enumerate(starts)
        ]
    }
    data["flight"] = {**data["flight"], "connect_timeout": 10.0, **flight}
    path = tmp / "linked.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def stub_vehicles(path: Path, rows: list[int]) -> dict[str, Any]:
    """The stub's mission file for these rows of a linked mission (ids and starts)."""
    full = resolved_mission(load_mission(path))
    full["vehicles"]["list"] = [full["vehicles"]["list"][k] for k in rows]
    return full


@contextmanager
def stub_process(
    tmp: Path, name: str, mission: dict[str, Any], base: int, speed: float
) -> Iterator[Path]:
    """``sitl-stub --mission M --base-port B --speed S`` in its own process, started as a
    user starts it; yields where its ground-truth report is once it has stopped."""
    (tmp / f"{name}.yaml").write_text(yaml.safe_dump(mission, sort_keys=False))
    report = tmp / f"{name}_report.json"
    cmd = [sys.executable, "-m", "sitl_stub", "--mission", str(tmp / f"{name}.yaml")]
    cmd += ["--base-port", str(base), "--speed", f"{speed:g}", "--report", str(report)]
    with open(tmp / f"{name}.err", "wb") as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err)
    try:
        assert proc.stdout is not None
        assert b"vehicles up" in proc.stdout.readline(), (tmp / f"{name}.err").read_text()
        yield report
    finally:
        proc.send_signal(signal.SIGTERM)  # the stub writes its report and exits
        proc.wait(20)


async def fly_links(path: Path, log: Path, speed: float | None = None) -> FlyOutcome:
    return await fly(
        load_mission(path), path, FlyOptions(log_dir=log, sitl_speed=speed, live=False)
    )


async def test_a_stub_at_speed_5_is_flown_in_its_own_time(tmp_path: Path) -> None:
    """The issue's flight: line_formation over explicit links against a separately
    started ``sitl-stub --speed 5``. Flown at 20 Hz of wall time (4 Hz of theirs) it
    ended "done" with two contacts; in their time it must end done with none."""
    base = next_base(5)
    path = linked_mission(tmp_path, base)
    log = tmp_path / "log"
    with stub_process(tmp_path, "stub", stub_vehicles(path, list(range(5))), base, 5.0) as rep:
        out = await fly_links(path, log)
    truth = json.loads(rep.read_text())
    assert out.result.ok, out.result.reason
    assert truth["collisions"] == []
    (clock,) = logged(log, "clock_rate")  # measured once, before arming; no drift after
    assert clock.fields["reason"] == "bring-up" and clock.fields["previous"] == 1.0
    assert clock.fields["speed"] == pytest.approx(5.0, rel=0.003)
    rates = clock.fields["rates"]
    assert sorted(rates) == ["1", "2", "3", "4", "5"]
    assert all(r == pytest.approx(5.0, rel=0.01) for r in rates.values()), rates
    arm = next(e for e in logged(log, "phase") if e.fields["phase"] == "arm")
    assert clock.t <= arm.t  # known before anything armed
    w_window = clock.wall - clock.fields["window"]
    for sid in range(1, 6):  # each as its own stamps say, fitted another way
        truth = own_rate(log / "flight.tlog", sid, w_window, clock.wall)
        assert rates[str(sid)] == pytest.approx(truth, rel=5e-3), (sid, truth)
    w0, w1 = phase_wall(log, "formation"), phase_wall(log, "hold")
    for system_id in range(1, 6):
        rate = setpoints_per_vehicle_second(log / "flight.tlog", system_id, w0, w1)
        assert_ticks_in_vehicle_time(rate, CONTROL_RATE)
    # the replay puts the log on the flight's time on both sides of the change of rate:
    # every event (ms wall stamps) where its t says, to within a control period (a
    # controller descheduled between reading its clock and stamping is a few ms late)
    replay = read_log(log)
    fit = replay.clock
    assert fit.speeds == (1.0, pytest.approx(5.0, rel=0.003))
    walls, ts = np.array([[e.wall, e.t] for e in replay.events]).T
    off = np.abs(fit.vehicle(walls) - ts)  # the wall stamps are ms: 5 ms of vehicle time
    assert np.median(off) < 0.01 and off.max() < 1 / CONTROL_RATE


def never_armed(report: Path) -> bool:
    """The stub's ground truth: no vehicle armed at any time, none took a mode we set."""
    truth = json.loads(report.read_text())
    return all(
        not v["armed"] and all(entry["event"] != "armed" for entry in v["log"])
        for v in truth["vehicles"]
    )


def test_clocks_that_disagree_are_refused_before_anything_arms(tmp_path: Path) -> None:
    """Vehicle 1 on a stub at --speed 1, vehicle 2 on another at --speed 3: no single
    time base serves both, so ``fly`` says so in one line naming them and their rates
    and exits non-zero, and neither stub ever saw an arming."""
    base = next_base(2)
    path = linked_mission(tmp_path, base, n=2)
    log = tmp_path / "log"
    with (
        stub_process(tmp_path, "slow", stub_vehicles(path, [0]), base, 1.0) as slow,
        stub_process(tmp_path, "fast", stub_vehicles(path, [1]), base + 1, 3.0) as fast,
    ):
        cli = [sys.executable, "-m", "swarm_ctl.cli", "fly", str(path), "--no-live"]
        done = subprocess.run(
            [*cli, "--log", str(log)],
            capture_output=True,
            text=True,
            timeout=120,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
    assert done.returncode == 1
    assert "Traceback" not in done.stderr
    (line,) = [x for x in done.stderr.splitlines() if "clocks disagree" in x]
    assert line.startswith("mission line_formation: aborted in phase abort: ")
    assert "vehicle 1 at 1.00×, vehicle 2 at 3.00×" in line, line
    assert never_armed(slow) and never_armed(fast)
    assert not logged(log, "clock_rate")
    assert [e.fields["phase"] for e in logged(log, "phase")] == ["connect", "abort"]


async def test_a_named_speed_the_vehicles_do_not_run_at_is_refused(tmp_path: Path) -> None:
    """``--sitl-speed 3`` with the mission's links says the vehicles run at 3×: against
    a stub at 1× the flight is refused before arming, saying both."""
    base = next_base(2)
    path = linked_mission(tmp_path, base, n=2)
    with stub_process(tmp_path, "stub", stub_vehicles(path, [0, 1]), base, 1.0) as report:
        out = await fly_links(path, tmp_path / "log", speed=3.0)
    assert not out.result.ok
    assert out.result.reason == (
        "the vehicles' clocks run at 1.00× wall time (vehicles 1, 2, from their "
        "LOCAL_POSITION_NED time_boot_ms), not at the 3.00× of --sitl-speed 3"
    )
    assert never_armed(report)


async def test_a_clock_that_slows_in_flight_is_followed(tmp_path: Path) -> None:
    """The vehicles' clock goes from 4× to 2.5× the wall in the formation (a simulator
    that can no longer keep up): the controller moves its clock to 2.5× (an event says
    so, once) and still flies 20 ticks a second of the vehicles' time, to the end. (The
    stub shares this process's event loop, so on a loaded host its time may lag 4× at
    bring-up: every rate taken is checked against the stub's own stamps.)"""
    base = next_base(5)
    path = linked_mission(tmp_path, base, telemetry_rates=LEAN_RATES)
    config = StubConfig(base_port=base, speed=4.0, tick=0.0025, mission=load_stub_mission(path))
    log = tmp_path / "log"
    # compiled kernels load in a worker thread that holds the interpreter: done before
    # the stub runs in this process, so that it does not slow the stub's time
    await asyncio.to_thread(Controller(load_mission(path).control_params).warm_up)
    async with Stub(config) as stub:
        flight = asyncio.create_task(fly_links(path, log))
        while not (log / "events.jsonl").exists() or not [
            e for e in logged(log, "phase") if e.fields["phase"] == "formation"
        ]:
            assert not flight.done(), flight.result().result.reason
            await asyncio.sleep(0.05)  # polling the log another task writes
        stub.clock.speed = 2.5  # from now on its time runs at 2.5× the wall
        changed = time.time()
        out = await flight
    assert out.result.ok, out.result.reason
    events = logged(log, "clock_rate")
    for e in events:  # each rate taken is the stub's own over the samples behind it
        stub_rate = own_rate(log / "flight.tlog", 1, e.wall - e.fields["window"], e.wall)
        assert e.fields["speed"] == pytest.approx(stub_rate, rel=5e-3), (e.fields, stub_rate)
    assert events[0].fields["reason"] == "bring-up"
    assert events[0].fields["speed"] == pytest.approx(4.0, rel=0.02)
    (moved,) = [e for e in events if e.wall > changed]  # once, to the new rate, not a blend
    assert moved.fields["reason"] == "drift"
    assert moved.fields["speed"] == pytest.approx(2.5, rel=0.003)
    assert moved.wall - changed < 6.0  # wall s to notice: the window, two looks, load
    w0 = moved.wall + 1.0
    w1 = phase_wall(log, "hold")
    rate = setpoints_per_vehicle_second(log / "flight.tlog", 1, w0, w1)
    assert_ticks_in_vehicle_time(rate, CONTROL_RATE)
