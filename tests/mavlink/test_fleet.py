"""The telemetry reducer: frames, identity, packet loss, health, supervision rules."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.mavlink import gcs, px4_modes
from swarm_ctl.mavlink.fleet import HEALTH_REQUIRED, FleetState
from swarm_ctl.mavlink.geo import MapProjection
from swarm_ctl.safety import supervisor
from tests.mavlink.conftest import HOME, over_the_wire, vehicle_mav


def mk(system_id: int, seq: int = 0) -> mavlink2.MAVLink:
    mav = vehicle_mav(system_id)
    mav.seq = seq
    return mav


def feed(fleet: FleetState, i: int, mav: mavlink2.MAVLink, msg: object, now: float = 0.0) -> None:
    """Pack with the vehicle's MAVLink object and parse back, as the wire would."""
    fleet.apply(i, over_the_wire(mav, msg), now)


def heartbeat(
    mode: str = "OFFBOARD", armed: bool = True, status: int = mavlink2.MAV_STATE_ACTIVE
) -> object:
    base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        base |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    return mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_QUADROTOR,
        mavlink2.MAV_AUTOPILOT_PX4,
        base,
        px4_modes.custom_mode(mode),
        status,
        gcs.MAVLINK_VERSION,
    )


def test_mode_encoding_matches_px4() -> None:
    assert px4_modes.custom_mode("OFFBOARD") == 393216
    assert px4_modes.custom_mode("AUTO.LOITER") == 50593792
    assert px4_modes.custom_mode("AUTO.LAND") == 100925440
    assert px4_modes.mode_name(100925440) == "AUTO.LAND"
    assert px4_modes.mode_name(3 << 16) == "POSCTL"


def test_vehicle_frame_is_placed_in_the_mission_frame() -> None:
    """A vehicle booted 30 m east, 40 m north of home reports local (0,0) there."""
    fleet = FleetState(np.array([1]), HOME)
    mav = mk(1)
    # what PX4 would report: its spherical reprojection (north 40, east 30), same altitude
    lat, lon = MapProjection(HOME[0], HOME[1]).reproject(40.0, 30.0)
    alt = HOME[2]
    # home of the vehicle = its boot point = local origin
    feed(
        fleet,
        0,
        mav,
        mavlink2.MAVLink_home_position_message(
            int(lat * 1e7), int(lon * 1e7), int(alt * 1000), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0
        ),
    )
    # now it has flown 5 m north, 2 m east, 10 m up (NED: x north, y east, z down)
    feed(fleet, 0, mav, mavlink2.MAVLink_local_position_ned_message(1000, 5, 2, -10, 1, 2, -3))
    assert fleet.located[0]
    np.testing.assert_allclose(fleet.pos[0], (32.0, 45.0), atol=0.02)  # 1e-7 deg ≈ 1 cm
    # turned by the meridian convergence at an origin 30 m east (5e-6 rad)
    np.testing.assert_allclose(fleet.vel[0], (2.0, 1.0), atol=1e-4)
    assert fleet.alt[0] == pytest.approx(10.0, abs=0.01)
    assert fleet.boot_s[0] == 1.0


def test_home_not_at_origin() -> None:
    """HOME_POSITION's local x/y/z offsets the origin (PX4 after a re-set home)."""
    fleet = FleetState(np.array([1]), HOME)
    mav = mk(1)
    feed(
        fleet,
        0,
        mav,
        mavlink2.MAVLink_home_position_message(
            int(HOME[0] * 1e7),
            int(HOME[1] * 1e7),
            int(HOME[2] * 1000),
            4.0,
            -3.0,
            -1.0,
            [1, 0, 0, 0],
            0,
            0,
            0,
        ),
    )
    feed(fleet, 0, mav, mavlink2.MAVLink_local_position_ned_message(0, 4.0, -3.0, -1.0, 0, 0, 0))
    np.testing.assert_allclose(fleet.pos[0], (0.0, 0.0), atol=1e-6)
    assert fleet.alt[0] == pytest.approx(0.0, abs=1e-6)


def test_foreign_system_ids_are_kept_apart() -> None:
    fleet = FleetState(np.array([3]), HOME)
    feed(fleet, 0, mk(7), heartbeat())
    assert fleet.heard_system_id[0] == 0 and fleet.foreign[0] == {7}
    feed(fleet, 0, mk(3), heartbeat())
    assert fleet.heard_system_id[0] == 3 and fleet.armed[0]
    assert fleet.mode(0) == "OFFBOARD"


def test_gcs_heartbeats_and_other_components_are_ignored() -> None:
    fleet = FleetState(np.array([1]), HOME)
    feed(fleet, 0, mk(1), gcs.heartbeat())
    camera = mavlink2.MAVLink(None, srcSystem=1, srcComponent=mavlink2.MAV_COMP_ID_CAMERA)
    feed(fleet, 0, camera, heartbeat())
    assert fleet.heard_system_id[0] == 0


def test_packet_loss_from_sequence_gaps_with_wrap() -> None:
    fleet = FleetState(np.array([1]), HOME)
    mav = mk(1, seq=250)
    for _ in range(3):
        feed(fleet, 0, mav, heartbeat())  # seq 250, 251, 252
    mav.seq = 4  # 253..255, 0..3 lost: 7 packets
    feed(fleet, 0, mav, heartbeat())
    assert fleet.lost[0] == 7 and fleet.received[0] == 4
    assert fleet.loss()[0] == pytest.approx(7 / 11)


def test_health_bits_and_battery() -> None:
    fleet = FleetState(np.array([1]), HOME)
    assert not fleet.sys_status_heard[0]
    bits = HEALTH_REQUIRED | mavlink2.MAV_SYS_STATUS_PREARM_CHECK
    msg = mavlink2.MAVLink_sys_status_message(bits, bits, bits, 0, 12000, -1, 73, 0, 0, 0, 0, 0, 0)
    feed(fleet, 0, mk(1), msg)
    assert fleet.sensors_ok[0] and fleet.prearm_ok[0] and fleet.battery[0] == 0.73
    unhealthy = bits & ~mavlink2.MAV_SYS_STATUS_SENSOR_GPS
    msg = mavlink2.MAVLink_sys_status_message(
        bits, bits, unhealthy, 0, 12000, -1, 73, 0, 0, 0, 0, 0, 0
    )
    feed(fleet, 0, mk(1), msg)
    assert not fleet.sensors_ok[0] and fleet.sys_status_heard[0]
    assert fleet.sensor_faults[0] == mavlink2.MAV_SYS_STATUS_SENSOR_GPS  # which one


def test_gps_fix_and_satellites() -> None:
    fleet = FleetState(np.array([1]), HOME)
    assert (fleet.gps_fix[0], fleet.gps_satellites[0]) == (-1, -1)  # never heard

    def gps(fix: int, sats: int) -> object:
        return mavlink2.MAVLink_gps_raw_int_message(0, fix, 0, 0, 0, 80, 120, 0, 0, sats)

    feed(fleet, 0, mk(1), gps(mavlink2.GPS_FIX_TYPE_3D_FIX, 11))
    assert (fleet.gps_fix[0], fleet.gps_satellites[0]) == (3, 11)
    feed(fleet, 0, mk(1, seq=1), gps(mavlink2.GPS_FIX_TYPE_2D_FIX, 255))  # 255: unknown
    assert (fleet.gps_fix[0], fleet.gps_satellites[0]) == (2, -1)


def test_supervisor_drops_each_reason_once() -> None:
    fleet = FleetState(np.array([1, 2, 3, 4, 5]), HOME)
    for i in range(5):
        feed(fleet, i, mk(i + 1), heartbeat(), now=10.0)
    feed(fleet, 1, mk(2), heartbeat(mode="POSCTL"), now=10.0)  # pilot took over
    feed(fleet, 2, mk(3), heartbeat(status=mavlink2.MAV_STATE_CRITICAL), now=10.0)  # failsafe
    feed(fleet, 3, mk(4), heartbeat(armed=False), now=10.0)
    fleet.heard[4] = 8.0  # silent for 2.5 s at t = 10.5
    active = np.ones(5, bool)
    vehicle_ids = [1, 2, 3, 4, 5]  # the mission's, here the same as the system ids
    drops = supervisor.check(fleet, active, 10.5, link_timeout=1.5, vehicle_ids=vehicle_ids)
    got = {d.vehicle_id: d.reason for d in drops}
    assert got == {
        2: "not offboard (now POSCTL)",
        3: "failsafe",
        4: "disarmed",
        5: "silent",
    }
    active[[1, 2, 3, 4]] = False
    assert supervisor.check(fleet, active, 10.5, 1.5, vehicle_ids) == ()
