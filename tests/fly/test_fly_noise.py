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
    # the controller's estimate found resets (it runs from the formation phase on) and
    # re-anchored them: each a jump of about the stub's 2 m
    found = [(e["t"], e["vehicle"]) for e in events if e["kind"] == "estimator_reset"]
    assert all(1.0 < e["jump"] < 3.0 for e in events if e["kind"] == "estimator_reset")
    start = next(e["t"] for e in events if e["kind"] == "phase" and e["phase"] == "formation")
    made = [
        (reset["t"], reset["sysid"])
        for reset in env["resets"]
        if start + 1.0 < reset["t"] < hold["t"]  # the stub's clock and ours: ~0.1 s apart
    ]
    assert made, "no reset while the formation flew: the estimate was not tested"
    for t, sysid in made:  # system id = vehicle id in this mission
        assert any(abs(t - when) < 1.0 and who == sysid for when, who in found), (t, sysid)
    assert len(found) <= len(env["resets"])
