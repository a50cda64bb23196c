"""The pre-flight rules on hand-made telemetry: every reason a vehicle is not ready, and
what is only a note (parameters fly will set, limits the vehicle lags behind)."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.mission import Mission
from swarm_ctl.safety import preflight
from swarm_ctl.safety.preflight import Rules, VehicleState, judge

STARTS = [(0.0, 0.0), (10.0, 0.0)]


def mission(**flight: Any) -> Mission:
    return Mission.model_validate(
        {
            "name": "t",
            "vehicles": {"list": [{"id": k + 1, "start": list(p)} for k, p in enumerate(STARTS)]},
            "formation": {"spacing": 10.0, "angle": "90deg"},
            "target": {"position": [100, 0], "approach_angle": "0deg", "reach_radius": 5},
            "limits": {"max_speed": 8.0, "max_accel": 4.0},
            "flight": flight,
        }
    )


def healthy(vehicle: int = 1, **changes: Any) -> VehicleState:
    """A vehicle the default rules find ready: at its start, everything in order."""
    state = VehicleState(
        vehicle_id=vehicle,
        link=f"udpin://0.0.0.0:{14539 + vehicle}",
        system_id=vehicle,
        autopilot=mavlink2.MAV_AUTOPILOT_PX4,
        mode="AUTO.LOITER",
        sys_status=True,
        prearm=True,
        home=True,
        gps_fix=mavlink2.GPS_FIX_TYPE_3D_FIX,
        satellites=10,
        battery=0.95,
        position=STARTS[vehicle - 1],
        params={"MPC_XY_VEL_MAX": 12.0, "MPC_ACC_HOR_MAX": 5.0},
    )
    return replace(state, **changes)


def one(state: VehicleState, **flight: Any) -> preflight.Verdict:
    """The verdict on ``state`` (vehicle 1) beside a healthy vehicle 2."""
    return judge(Rules.from_mission(mission(**flight)), [state, healthy(2)])[0]


def test_a_vehicle_in_order_is_ready() -> None:
    v = one(healthy())
    assert v.ready and v.problems == () and v.notes == ()
    assert v.cells["verdict"] == "READY"
    assert v.cells["system"] == "1/1 PX4" and v.cells["gps"] == "3D, 10 sat"
    assert v.cells["battery"] == "95%" and v.cells["position"] == "0.0 m off start"
    assert v.cells["fence"] == "none" and v.cells["params"] == "ok"


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"armed": True, "mode": "OFFBOARD"}, "already armed (in OFFBOARD)"),
        ({"sys_status": False}, "no SYS_STATUS: health unknown"),
        (
            {"sensor_faults": mavlink2.MAV_SYS_STATUS_SENSOR_3D_MAG},
            "sensors not healthy: magnetometer",
        ),
        ({"prearm": False}, "PX4's pre-arm check fails (SYS_STATUS PREARM_CHECK clear)"),
        (
            {"prearm": False, "texts": ("Preflight Fail: heading estimate not stable",)},
            "PX4's pre-arm check fails: Preflight Fail: heading estimate not stable",
        ),
        ({"home": False}, "home position unknown"),
        ({"gps_fix": -1}, "no GPS_RAW_INT: GPS fix unknown"),
        ({"gps_fix": mavlink2.GPS_FIX_TYPE_2D_FIX}, "GPS fix 2D, needs 3D or better"),
        ({"satellites": 4}, "GPS sees 4 satellites, needs 6"),
        ({"battery": 0.79}, "battery 79% below flight.min_battery 80%"),
        ({"battery": math.nan}, "battery level unknown"),
        ({"position": (3.0, 4.5)}, "5.4 m from its start (0, 0); flight.start_tolerance is 5 m"),
        ({"position": (math.nan, math.nan)}, "position unknown"),
    ],
)
def test_each_reason_not_to_fly(changes: dict[str, Any], reason: str) -> None:
    v = one(healthy(**changes))
    assert not v.ready
    assert len(v.problems) == 1 and reason in v.problems[0], v.problems
    assert v.cells["verdict"] == f"NOT READY: {v.problems[0]}"


def test_the_boundaries_are_inclusive() -> None:
    """At exactly the minimum battery, tolerance and satellites a vehicle may fly."""
    v = one(healthy(battery=0.8, position=(3.0, 4.0), satellites=preflight.MIN_SATELLITES))
    assert v.ready, v.problems
    assert one(healthy(gps_fix=mavlink2.GPS_FIX_TYPE_RTK_FIXED)).ready


def test_a_silent_link_or_another_system_id_is_the_whole_story() -> None:
    silent = one(VehicleState(1, "udpin://0.0.0.0:14540", link_error="no heartbeat within 3 s"))
    assert silent.problems == ("no heartbeat within 3 s",) and silent.cells["system"] == "silent"
    wrong = one(VehicleState(1, "udpin://0.0.0.0:14540", link_error="answers with 7", foreign=(7,)))
    assert wrong.cells["system"] == "answers as 7" and wrong.cells["health"] == "–"


FENCE = [[-5.0, -5.0], [8.0, -5.0], [8.0, 5.0], [-5.0, 5.0]]  # vehicle 2's start is outside


def test_a_start_outside_the_geofence() -> None:
    rules = Rules.from_mission(mission(geofence={"polygon": FENCE}))
    first, second = judge(rules, [healthy(1), healthy(2)])
    assert first.ready and first.cells["fence"] == "inside"
    assert second.problems == (
        "start (10, 0) is outside flight.geofence.polygon",
        "stands at (10.0, 0.0), outside flight.geofence.polygon",
    )
    assert second.cells["fence"] == "outside"


def test_standing_outside_the_fence_though_the_start_is_inside() -> None:
    v = one(healthy(position=(-7.0, 0.0)), geofence={"polygon": FENCE}, start_tolerance=10.0)
    assert v.problems == ("stands at (-7.0, 0.0), outside flight.geofence.polygon",)


def test_parameters_fly_sets_are_notes_not_reasons() -> None:
    """fly sets flight.px4_params after the check: a different value now is what will
    change, and only an unreadable one stops the vehicle (fly could not set it)."""
    params = {"MPC_XY_VEL_P_ACC": 4.0, "MPC_XY_VEL_MAX": 12.0}
    state = healthy(params={"MPC_XY_VEL_P_ACC": 1.8, "MPC_XY_VEL_MAX": 12.0, "MPC_ACC_HOR_MAX": 5})
    v = one(state, px4_params=params)
    assert v.ready and v.notes == ("MPC_XY_VEL_P_ACC will be set: now 1.8 → 4",)
    assert v.cells["params"] == "1 to set"
    unreadable = healthy(
        params={"MPC_XY_VEL_P_ACC": "no PARAM_VALUE after 3 tries", "MPC_XY_VEL_MAX": 12.0}
    )
    v = one(unreadable, px4_params=params)
    assert v.problems == (
        "MPC_XY_VEL_P_ACC cannot be read (no PARAM_VALUE after 3 tries), so fly cannot set it",
    )


def test_limits_below_the_mission_are_a_note_unless_fly_raises_them() -> None:
    slow = healthy(params={"MPC_XY_VEL_MAX": 6.0, "MPC_ACC_HOR_MAX": 5.0})
    v = one(slow)
    assert v.ready and v.cells["params"] == "ok, 1 low"
    assert v.notes == (
        "MPC_XY_VEL_MAX = 6 is below the mission's 8: the vehicle will not follow faster "
        "commands (set flight.px4_params)",
    )
    raised = one(slow, px4_params={"MPC_XY_VEL_MAX": 10.0})
    assert raised.notes == ("MPC_XY_VEL_MAX will be set: now 6 → 10",)


def test_the_table_has_a_row_per_vehicle_and_shared_notes_once() -> None:
    rules = Rules.from_mission(mission(px4_params={"MPC_XY_VEL_P_ACC": 4.0}))
    params = {"MPC_XY_VEL_P_ACC": 1.8, "MPC_XY_VEL_MAX": 12.0, "MPC_ACC_HOR_MAX": 5.0}
    verdicts = judge(rules, [healthy(1, params=params), healthy(2, params=params, battery=0.5)])
    lines = preflight.table(verdicts).splitlines()
    assert lines[0].split() == list(preflight.COLUMNS)
    assert lines[1].startswith("1 ") and lines[1].endswith("  READY")
    assert lines[2].endswith("NOT READY: battery 50% below flight.min_battery 80%")
    assert lines[0].index("verdict") == lines[1].index("READY") == lines[2].index("NOT READY")
    assert lines[3:] == ["  vehicles 1, 2: MPC_XY_VEL_P_ACC will be set: now 1.8 → 4"]
    assert preflight.summary(verdicts) == "1 of 2 vehicles ready"
