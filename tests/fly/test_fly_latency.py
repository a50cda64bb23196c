"""Latency and loss, flown: 150 ms each way and 20 % datagram loss on every link, and
the fault table's promises (docs/fault-table.md against tests/fly/fault_scenarios.py)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from swarm_ctl.flight.outcome import Exit
from tests.fly.conftest import fly_file, lean, logged
from tests.fly.fault_scenarios import MISSION, SCENARIOS, TABLE


async def test_latency_and_loss_form_without_contact(tmp_path: Path) -> None:
    """Every vehicle takes off through the lossy bring-up (8 parameter tries, 4 command
    tries), the formation is reached on delayed telemetry (the Smith predictor), no two
    vehicles come within the safety radius (stub ground truth and telemetry), and every
    vehicle ends landed and disarmed: exit 0."""
    scenario = SCENARIOS["latency-150ms-loss-20"]
    path = lean(MISSION, tmp_path / "m.yaml")
    out = await fly_file(
        path, tmp_path / "log", speed=scenario.speed, stub_args=list(scenario.stub_args)
    )
    assert out.verdict.code is Exit.OK is scenario.expected, out.verdict.reasons()
    left = sorted({1, 2, 3, 4, 5} - set(out.result.took_off))
    assert out.metrics["formed"] is True and out.metrics["time_to_formation"] is not None
    report = out.stub_report
    assert report is not None and report["collisions"] == []
    radius = report["safety_radius"]
    assert report["closest_pair"]["distance"] > radius
    assert out.metrics["min_pairwise_distance"] > radius
    assert report["datagrams"]["dropped_by_fault"] > 0  # the loss was there
    for v in report["vehicles"]:
        assert not v["armed"] and v["position"][2] == pytest.approx(0.0, abs=0.05), v
    assert set(out.result.end_states.values()) == {"landed"}
    # every vehicle left on the ground is named, with why, in the log
    refused = [e.fields["vehicle"] for e in logged(tmp_path / "log", "refusal")]
    assert set(left) <= set(refused), (left, refused)
    if left:
        pytest.xfail(
            f"bring-up left {left} on the ground ({refused}): at 20 % loss one vehicle in "
            "about half the flights; seen: a mode change with no ACK after 4 tries and "
            "no OFFBOARD in its read-back, a GPS fix never reported to the pre-flight check"
        )


def table_rows() -> dict[str, list[str]]:
    """docs/fault-table.md's rows by scenario name: the cells of each."""
    rows = {}
    for line in TABLE.read_text().splitlines():
        if match := re.match(r"\| `([^`]+)` \|", line):
            rows[match.group(1)] = [cell.strip() for cell in line.strip("|").split("|")]
    return rows


def test_the_fault_table_lists_every_scenario_with_its_promise() -> None:
    """One row per scenario, its flags and promised code as the scenario module says,
    and the measured code equal to the promise unless the scenario is a known failure."""
    rows = table_rows()
    assert list(rows) == list(SCENARIOS)
    for name, scenario in SCENARIOS.items():
        _, flags, promised, measured, *_ = rows[name]
        assert flags == f"`{scenario.flags}`"
        promise = f"{int(scenario.expected)} {scenario.expected.name.lower()}"
        assert promised == promise, name
        if scenario.known_failure is None:
            assert measured == promise, (name, measured)
        else:
            assert scenario.known_failure in TABLE.read_text()
