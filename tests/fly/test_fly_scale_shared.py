"""Scale: 250 vehicles over one shared UDP port, bring-up and formation at 20 Hz.

The stub runs in real time in its own process (light telemetry: 20 Hz position), every
vehicle sending to the one port the mission's ``vehicles.link`` names. The flight is
held from the dashboard's "hold all" once the formation phase has lasted a few seconds.
What is asserted holds on a loaded two-core machine: nobody is dropped, PX4's offboard
proof of life never lapses for any vehicle, and each got setpoints at well over half the
control rate; the figures themselves (rate, gaps, tick lag) are printed (``-s``), and
``benchmarks/bench_fly.py --shared`` measures them properly.
"""

from __future__ import annotations

import asyncio
import math
from pathlib import Path
from typing import Any

import pytest
import yaml

from swarm_ctl.flight.operator import OperatorChannel
from swarm_ctl.view.snapshot import SwarmSnapshot
from tests.fly.conftest import Recorder, fly_file, next_base

N = 250
WINDOW = 4.0  # vehicle seconds of formation flight before the hold
RATE = 20.0


class HoldAfterFormation(Recorder):
    """Commands "hold all" once the formation phase has lasted WINDOW seconds."""

    def __init__(self, channel: OperatorChannel) -> None:
        super().__init__()
        self.channel = channel
        self.formation_from: float | None = None
        self.task: asyncio.Task[str] | None = None
        self.in_formation: list[int] = []  # vehicles steered, per formation snapshot

    def snapshot(self, snapshot: SwarmSnapshot) -> None:
        super().snapshot(snapshot)
        if snapshot.phase != "formation":
            return
        self.in_formation.append(sum(v.role != "dropped" for v in snapshot.vehicles))
        if self.formation_from is None:
            self.formation_from = snapshot.t
        if self.task is None and snapshot.t - self.formation_from >= WINDOW:
            self.task = asyncio.get_running_loop().create_task(self.channel.command("hold"))


def mission(path: Path, port: int) -> Path:
    """N vehicles on a 12 m grid, one link, a centred line flying east, lean telemetry."""
    side = math.ceil(math.sqrt(N))
    data: dict[str, Any] = {
        "name": f"shared{N}",
        "vehicles": {
            "link": f"udpin://127.0.0.1:{port}",
            "list": [
                {"id": i + 1, "start": [12.0 * (i % side), 12.0 * (i // side)]} for i in range(N)
            ],
        },
        "formation": {"shape": "centred", "spacing": 10.0, "angle": "90deg"},
        "target": {"position": [5000.0, 0.0], "approach_angle": "0deg", "reach_radius": 10.0},
        "limits": {"max_speed": 8.0, "max_accel": 4.0},
        "flight": {
            "altitude": 6.0,
            "control_rate": RATE,
            "abort_action": "hold",
            "min_vehicles": N,
            "connect_timeout": 120.0,
            "telemetry_rates": {"LOCAL_POSITION_NED": 20.0},
        },
        "safety_radius": 2.0,
    }
    path.write_text(yaml.safe_dump(data))
    return path


def _offboard_time(log: list[dict[str, Any]]) -> float:
    """Vehicle seconds a vehicle spent in OFFBOARD, from its ground-truth mode log."""
    start = next(e["t"] for e in log if e["event"] == "OFFBOARD")
    end = next(e["t"] for e in log if e["t"] > start and e["event"].startswith("AUTO"))
    return float(end - start)


@pytest.mark.timeout(600)
async def test_250_vehicles_over_one_port(tmp_path: Path) -> None:
    channel = OperatorChannel()
    viewer = HoldAfterFormation(channel)
    path = mission(tmp_path / "shared.yaml", next_base(1))
    out = await fly_file(
        path,
        tmp_path / "log",
        speed=1.0,
        stub_args=["--rates", "light"],
        viewers=[viewer],
        operator=channel,
        sitl="stub",
    )
    r = out.result
    assert r.reason == "operator: hold all", r.reason  # ended by the hold, nothing else
    assert not r.drops
    assert viewer.in_formation and min(viewer.in_formation) == N
    truth = out.stub_report
    assert truth is not None and len(truth["vehicles"]) == N
    rates = []
    for v in truth["vehicles"]:
        assert v["armed"] and v["mode"] == "AUTO.LOITER", v["sysid"]  # held in the air
        assert not any(e["event"].startswith("failsafe") for e in v["log"]), v["log"]
        assert v["setpoints_dropped"] == 0
        rates.append(v["setpoints_accepted"] / _offboard_time(v["log"]))
    rates.sort()
    print(
        f"\n{N} vehicles, one port: setpoints per vehicle in OFFBOARD "
        f"min {rates[0]:.1f} / median {rates[N // 2]:.1f} Hz (control {RATE:g} Hz); "
        f"late ticks {r.late_ticks}, worst tick lag {r.worst_tick_lag * 1e3:.0f} ms"
    )
    assert rates[0] > RATE / 2
