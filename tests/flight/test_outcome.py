"""The verdict on a flight: which record gives which exit code, and what the line says.

The flights in tests/fly check the same verdicts end to end (through the stub); here
each rule is taken alone, on the records a flight leaves (FlightResult, the stub's
ground-truth report), including the combinations a flight rarely produces on demand.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from swarm_ctl.flight.journal import FlightResult, Phase
from swarm_ctl.flight.outcome import (
    HEADLINE,
    MEANING,
    PRECEDENCE,
    Exit,
    SeparationRecord,
    end_states,
    judge,
)
from swarm_ctl.safety import supervisor
from swarm_ctl.safety.result import Intervention


def flown(**changes: Any) -> FlightResult:
    """A completed flight of vehicles 1..3: formed, all landed and disarmed."""
    result = FlightResult(ok=True, phase=Phase.DONE, arrived=True, formed=True)
    result.took_off = [1, 2, 3]
    result.end_states = {1: "landed", 2: "landed", 3: "landed"}
    for key, value in changes.items():
        setattr(result, key, value)
    return result


def contact(kind: str, a: int, b: int) -> dict[str, Any]:
    return {"kind": kind, "a": a, "b": b, "t_start": 41.25, "t_end": 41.5, "min_distance": 0.4}


def test_a_clean_flight_is_ok_and_says_what_went_right() -> None:
    verdict = judge(flown(), {"collisions": []})
    assert verdict.code is Exit.OK and verdict.ok and verdict.findings == ()
    assert verdict.line("m", "/log") == (
        "mission m: done: formation reached, 3 vehicles landed and disarmed (exit 0, log in /log)"
    )


def test_a_vehicle_dropped_and_landed_keeps_the_flight_ok_and_is_named() -> None:
    drop = supervisor.Drop(2, 3, 30.0, "battery critical", "land")
    verdict = judge(flown(drops=[drop]))
    assert verdict.ok
    assert verdict.summary.endswith("; vehicle 3 left the formation (battery critical)")


@pytest.mark.parametrize(
    ("changes", "code", "words"),
    [
        ({"formed": False}, Exit.NOT_FORMED, "the formation was not reached at the target"),
        (
            {"formed": False, "arrived": False},
            Exit.NOT_FORMED,
            "(the leader never reached the target)",
        ),
        ({"end_states": {1: "landed", 2: "silent", 3: "landed"}}, Exit.LOST, "2 is silent"),
        ({"end_states": {1: "landed", 2: "landed", 3: "armed"}}, Exit.NOT_DOWN, "3 is still"),
        (
            {"took_off": [1, 2], "end_states": {1: "landed", 2: "landed", 3: "silent"}},
            Exit.NOT_DOWN,
            "vehicle 3 may still be armed on the ground (silent since it armed)",
        ),
        (
            {"ok": False, "phase": Phase.ABORT, "reason": "stopped by operator (signal)"},
            Exit.ABORTED,
            "stopped by operator (signal)",
        ),
        (
            {"ok": False, "phase": Phase.ABORT, "reason": "only 1 of 3 ready", "took_off": []},
            Exit.NOT_STARTED,
            "only 1 of 3 ready",
        ),
        ({"simulator_died": "sitl stub died mid-flight (exit -9)"}, Exit.SIM_DIED, "exit -9"),
        (
            {"separation_breaches": [{"t": 12.5, "a": 1, "b": 2, "distance": 0.7, "limit": 2.0}]},
            Exit.COLLISION,
            "vehicles 1 and 2 came 0.70 m apart from t=12.5 s, inside the safety radius 2 m",
        ),
    ],
)
def test_each_finding_has_its_code(changes: dict[str, Any], code: Exit, words: str) -> None:
    verdict = judge(flown(**changes))
    assert verdict.code is code
    assert words in verdict.reasons()
    assert verdict.line("m", "d").startswith(f"mission m: {HEADLINE[code]}: ")
    assert verdict.line("m", "d").endswith(f"(exit {int(code)}, log in d)")


def test_ground_truth_collisions_name_mission_ids() -> None:
    report = {"collisions": [contact("vehicle", 12, 13), contact("obstacle", 13, 0)]}
    verdict = judge(flown(), report, vehicle_of_system={12: 2, 13: 3})
    assert verdict.code is Exit.COLLISION
    texts = [f.text for f in verdict.findings]
    assert texts == [
        "collision of vehicles 2 and 3 at t=41.2 s, 0.40 m apart (simulator ground truth)",
        "collision of vehicle 3 and obstacle 0 at t=41.2 s, 0.40 m apart (simulator ground truth)",
    ]


def test_the_most_serious_finding_gives_the_code_and_all_are_listed() -> None:
    """A dead simulator silences every vehicle: the cause (SIM_DIED) comes before its
    consequences (LOST), and a collision before both; the line keeps every reason."""
    result = flown(
        ok=False,
        phase=Phase.ABORT,
        reason="sitl stub died mid-flight",
        simulator_died="sitl stub died mid-flight",
        end_states={1: "silent", 2: "silent", 3: "silent"},
        formed=False,
    )
    verdict = judge(result)
    assert verdict.code is Exit.SIM_DIED
    assert [f.code for f in verdict.findings] == [Exit.SIM_DIED] + [Exit.LOST] * 3 + [Exit.ABORTED]
    # an aborted flight is not also "not formed": it had no chance to form
    assert Exit.NOT_FORMED not in {f.code for f in verdict.findings}
    with_collision = judge(result, {"collisions": [contact("vehicle", 1, 2)]})
    assert with_collision.code is Exit.COLLISION


def test_every_code_has_a_meaning_a_headline_and_a_rank() -> None:
    assert set(MEANING) == set(HEADLINE) == set(Exit)
    assert set(PRECEDENCE) == set(Exit) - {Exit.OK, Exit.ERROR, Exit.BAD_INPUT}
    assert len({int(c) for c in Exit}) == len(Exit)


def test_as_dict_is_what_the_log_and_metrics_get() -> None:
    verdict = judge(flown(end_states={1: "landed", 2: "silent", 3: "landed"}))
    assert verdict.as_dict() == {
        "code": 6,
        "name": "lost",
        "reasons": [{"code": "lost", "text": "vehicle 2 is silent at the end: not known landed"}],
        "summary": "vehicle 2 is silent at the end: not known landed",
    }


def test_end_states_from_the_telemetry() -> None:
    armed_by_us = np.array([True, True, True, False])
    armed = np.array([False, True, True, True])
    heard = np.array([True, True, False, True])
    assert end_states([7, 8, 9, 10], armed_by_us, armed, heard) == {
        7: "landed",
        8: "armed",
        9: "silent",  # last heard armed, but that is old news
    }


def separation(a: int, b: int, d: float) -> Intervention:
    return Intervention(a, "separation", d, 4.0, other=b)


def test_separation_record_counts_episodes_inside_the_safety_radius() -> None:
    record = SeparationRecord([11, 12, 13], safety_radius=2.0)
    heard = np.ones(3, bool)
    record.update(1.0, [separation(0, 1, 3.0)], heard)  # inside min_separation only
    assert record.breaches == []
    record.update(1.1, [separation(0, 1, 1.5)], heard)
    record.update(1.2, [separation(1, 0, 1.2)], heard)  # the same pair, closer
    record.update(1.3, [], heard)  # apart again
    record.update(2.0, [separation(0, 1, 1.9)], heard)  # a second episode
    assert record.breaches == [
        {"t": 1.1, "a": 11, "b": 12, "distance": 1.2, "limit": 2.0},
        {"t": 2.0, "a": 11, "b": 12, "distance": 1.9, "limit": 2.0},
    ]


def test_separation_record_ignores_a_silent_vehicles_last_position() -> None:
    record = SeparationRecord([1, 2, 3], safety_radius=2.0)
    record.update(5.0, [separation(0, 2, 0.5)], np.array([True, True, False]))
    assert record.breaches == []
