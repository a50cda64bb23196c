"""line_formation flown through the stub in estimator noise, estimator resets and wind
(the mission's ``simulation`` settings, which ``fly`` hands the stub): the mission
keeps its promise (formed at the target, nobody closer than the safety radius, every
vehicle landed, exit 0) and the separation monitor never fires."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

from swarm_ctl.flight.outcome import Exit
from tests.fly.conftest import ROOT, fly_file, lean, variant

SPEED = 6.0


def test_line_formation_in_noise_resets_and_wind_keeps_its_promise(tmp_path: Path) -> None:
    base = lean(ROOT / "missions" / "line_formation.yaml", tmp_path / "lean.yaml")
    path = variant(
        base,
        tmp_path / "windy.yaml",
        simulation={
            "lag": 0.25,
            "seed": 3,
            "noise": {"position": 0.3, "velocity": 0.1},
            "ekf_resets": {"interval": 40.0, "size": 2.0},
            "wind": {"speed": 5.0, "direction": "60deg", "gust": 1.0},
        },
    )
    outcome = asyncio.run(fly_file(path, tmp_path / "log", speed=SPEED))
    r = outcome.result
    assert r.ok, r.reason
    assert outcome.verdict.code is Exit.OK, outcome.verdict.line("windy", outcome.log_dir)
    assert r.arrived and r.formed and not r.drops
    lines = (outcome.log_dir / "events.jsonl").read_text().splitlines()
    events = [json.loads(line) for line in lines]
    hold = next(e for e in events if e["kind"] == "phase" and e["phase"] == "hold")
    assert hold["formed"] is True
    assert [e["state"] for e in events if e["kind"] == "formation"] == ["reached"]  # no flap
    assert r.separation_breaches == []
    separation = [e for e in events if e["kind"] == "envelope" and "separation" in json.dumps(e)]
    assert separation == []
    report = outcome.stub_report
    assert report is not None and report["collisions"] == []
    env = report["environment"]
    assert env["wind"]["speed"] == 5.0 and env["noise"]["pos"] == 0.3
    assert env["resets"], "no estimator reset happened: the test would not test them"
    assert {reset["sysid"] for reset in env["resets"]} <= {1, 2, 3, 4, 5}
    assert all(not v["armed"] for v in report["vehicles"])
