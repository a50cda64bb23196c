"""The supervisor's drop rules, on a fleet fed real MAVLink messages (no sockets)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.mavlink import px4_modes
from swarm_ctl.mavlink.fleet import FleetState
from swarm_ctl.safety import supervisor

HOME = (47.397742, 8.545594, 488.0)
NOW = 100.0
TIMEOUT = 1.5
MAV_STATE_ACTIVE = mavlink2.MAV_STATE_ACTIVE
MAV_STATE_CRITICAL = mavlink2.MAV_STATE_CRITICAL
MAV_STATE_EMERGENCY = mavlink2.MAV_STATE_EMERGENCY
CHARGE_OK = mavlink2.MAV_BATTERY_CHARGE_STATE_OK
CHARGE_LOW = mavlink2.MAV_BATTERY_CHARGE_STATE_LOW
CHARGE_CRITICAL = mavlink2.MAV_BATTERY_CHARGE_STATE_CRITICAL
CHARGE_EMERGENCY = mavlink2.MAV_BATTERY_CHARGE_STATE_EMERGENCY


class Vehicle:
    """Vehicle row ``row`` of ``fleet``: its messages are packed and parsed back, as the
    wire would carry them, then folded in with :meth:`FleetState.apply`."""

    def __init__(self, fleet: FleetState, row: int) -> None:
        self.fleet, self.row = fleet, row
        sysid = int(fleet.expected_system_ids[row])
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.parser = mavlink2.MAVLink(None, 255, 190)

    def send(self, msg: Any, at: float = NOW) -> None:
        raw = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        (decoded,) = self.parser.parse_buffer(raw)
        self.fleet.apply(self.row, decoded, at)

    def heartbeat(
        self,
        mode: str = "OFFBOARD",
        armed: bool = True,
        status: int = MAV_STATE_ACTIVE,
        at: float = NOW,
    ) -> None:
        base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if armed:
            base |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        custom = px4_modes.custom_mode(mode)
        self.send(mavlink2.MAVLink_heartbeat_message(2, 12, base, custom, status, 3), at)

    def battery(self, charge_state: int, at: float = NOW) -> None:
        cells = [3700] * 10
        msg = mavlink2.MAVLink_battery_status_message(
            0, 1, 1, 2500, cells, 1000, -1, -1, 40, charge_state=charge_state
        )
        self.send(msg, at)


def flying(n: int, at: float = NOW) -> tuple[FleetState, list[Vehicle]]:
    """``n`` vehicles armed in OFFBOARD, healthy, battery fine, all heard at ``at``."""
    fleet = FleetState(np.arange(1, n + 1), HOME)
    vehicles = [Vehicle(fleet, i) for i in range(n)]
    for v in vehicles:
        v.heartbeat(at=at)
        v.battery(CHARGE_OK, at=at)
    return fleet, vehicles


def vehicle_ids(fleet: FleetState) -> list[int]:
    """The mission's ids of the rows: not the system ids, so a mix-up shows."""
    return [100 + row for row in range(fleet.n)]


def drops(fleet: FleetState, active: np.ndarray | None = None) -> dict[int, tuple[str, str]]:
    """Row → (reason, action) of every drop at NOW, checking one drop per row and that
    the caller's mask is left as it was (check is pure)."""
    mask = np.ones(fleet.n, bool) if active is None else active
    before = mask.copy()
    found = supervisor.check(fleet, mask, NOW, TIMEOUT, vehicle_ids(fleet))
    assert np.array_equal(mask, before)
    assert all(d.vehicle_id == vehicle_ids(fleet)[d.index] for d in found)
    assert len({d.index for d in found}) == len(found), "a vehicle dropped twice"
    assert all(d.t == NOW for d in found)
    return {d.index: (d.reason, d.action) for d in found}


def test_a_healthy_fleet_keeps_everyone() -> None:
    fleet, _ = flying(4)
    assert supervisor.check(fleet, np.ones(4, bool), NOW, TIMEOUT, vehicle_ids(fleet)) == ()


def test_silent_after_the_link_timeout() -> None:
    fleet, vehicles = flying(3, at=NOW - 2.0)
    vehicles[0].heartbeat()  # heard now
    vehicles[2].heartbeat(at=NOW - TIMEOUT)  # exactly one timeout ago: still heard
    assert drops(fleet) == {1: ("silent", "")}


@pytest.mark.parametrize("status", [MAV_STATE_CRITICAL, MAV_STATE_EMERGENCY])
def test_failsafe_on_critical_or_emergency_status(status: int) -> None:
    fleet, vehicles = flying(3)
    vehicles[2].heartbeat(status=status)
    assert drops(fleet) == {2: ("failsafe", "")}


def test_disarmed() -> None:
    fleet, vehicles = flying(3)
    vehicles[0].heartbeat(armed=False)
    assert drops(fleet) == {0: ("disarmed", "")}


@pytest.mark.parametrize("mode", ["POSCTL", "AUTO.LOITER", "AUTO.RTL", "AUTO.LAND"])
def test_not_offboard_names_the_mode_it_is_in(mode: str) -> None:
    fleet, vehicles = flying(3)
    vehicles[1].heartbeat(mode=mode)
    assert drops(fleet) == {1: (f"not offboard (now {mode})", "")}


@pytest.mark.parametrize("charge", [CHARGE_CRITICAL, CHARGE_EMERGENCY])
def test_battery_critical_in_offboard_is_landed(charge: int) -> None:
    fleet, vehicles = flying(3)
    vehicles[0].battery(CHARGE_LOW)  # only a warning
    vehicles[1].battery(charge)
    assert drops(fleet) == {1: ("battery critical", "land")}


def test_the_first_rule_that_applies_wins() -> None:
    """Order: silent, failsafe, disarmed, not offboard, battery critical."""
    fleet, vehicles = flying(5)
    critical = MAV_STATE_CRITICAL
    vehicles[0].heartbeat(mode="POSCTL", armed=False, status=critical, at=NOW - 5.0)
    vehicles[1].heartbeat(mode="POSCTL", armed=False, status=critical)
    vehicles[2].heartbeat(mode="POSCTL", armed=False)
    vehicles[3].heartbeat(mode="AUTO.RTL")  # PX4's own battery failsafe switched mode
    for v in vehicles[:4]:
        v.battery(CHARGE_CRITICAL, at=NOW - 5.0 if v.row == 0 else NOW)
    assert drops(fleet) == {
        0: ("silent", ""),
        1: ("failsafe", ""),
        2: ("disarmed", ""),
        3: ("not offboard (now AUTO.RTL)", ""),  # left to PX4: no land from us
    }


def test_inactive_rows_are_never_dropped() -> None:
    fleet, vehicles = flying(4, at=NOW - 5.0)  # everyone silent
    vehicles[1].heartbeat(mode="POSCTL", armed=False, status=MAV_STATE_EMERGENCY)
    vehicles[2].heartbeat()
    vehicles[2].battery(CHARGE_EMERGENCY)
    vehicles[3].heartbeat()
    active = np.array([False, False, False, True])
    assert drops(fleet, active) == {}
    active[2] = True
    assert drops(fleet, active) == {2: ("battery critical", "land")}


@pytest.mark.parametrize(
    ("height", "reason"), [(0.1, "disarmed on the ground"), (12.0, "disarmed")]
)
def test_disarmed_on_the_ground_is_not_disarmed_in_the_air(height: float, reason: str) -> None:
    """PX4's preflight auto-disarm as the climb begins leaves a vehicle on the ground;
    one disarmed 12 m up fell, even once PX4's land detector says it is down."""
    fleet, vehicles = flying(2)
    lat, lon, alt = HOME
    origin = mavlink2.MAVLink_gps_global_origin_message(
        int(lat * 1e7), int(lon * 1e7), int(alt * 1e3)
    )
    for v in vehicles:
        v.send(origin)
        v.send(mavlink2.MAVLink_local_position_ned_message(1000, 0.0, 0.0, -height, 0, 0, 0))
        v.send(mavlink2.MAVLink_extended_sys_state_message(0, mavlink2.MAV_LANDED_STATE_ON_GROUND))
    vehicles[0].heartbeat(armed=False)
    assert fleet.alt[0] == pytest.approx(height)
    assert drops(fleet) == {0: (reason, "")}


def test_everyone_silent_at_once_waits_for_the_common_timeout() -> None:
    """A simulator the host stopped for a moment (or one radio for the swarm) silences
    every vehicle at once: nobody is dropped before COMMON_SILENCE_FACTOR link timeouts,
    then everybody is; one vehicle silent while the others talk is dropped at once."""
    factor = supervisor.COMMON_SILENCE_FACTOR
    fleet, _ = flying(3, at=NOW - 2 * TIMEOUT)
    assert drops(fleet) == {}
    fleet, _ = flying(3, at=NOW - (factor + 0.5) * TIMEOUT)
    assert drops(fleet) == {i: ("silent", "") for i in range(3)}
    fleet, vehicles = flying(3, at=NOW - 2 * TIMEOUT)
    vehicles[1].heartbeat()
    vehicles[1].battery(CHARGE_OK)
    assert drops(fleet) == {0: ("silent", ""), 2: ("silent", "")}
