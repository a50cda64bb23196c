"""Telemetry: which messages each vehicle streams, when, and how each one is built.

Each vehicle has two MAVLink links, as PX4 SITL has two instances: the API/offboard link
streams PX4's "onboard" profile, the ground-station link its "normal" profile with SITL's
overrides. A ``light`` profile keeps only 20 Hz position on both, for big swarms.
SET_MESSAGE_INTERVAL changes one vehicle's stream on the link it came in on. Each link's
scheduler keeps a next-due time per (stream, vehicle) in numpy arrays so deciding what is
due costs one vector comparison per stream per tick, whatever the swarm size; the builders
pack frames with ``wire`` (no pymavlink CRC in the hot path).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from . import wire
from .actions import text_chunks
from .battery import BatteryWarning
from .dynamics import Snapshot
from .setpoints import FRAME_LOCAL_NED, IGNORE_YAW, IGNORE_YAW_RATE
from .signing import Signing

if TYPE_CHECKING:
    from .geo import GeoPoint
    from .vehicle import Vehicle

__all__ = ["Encoder", "Scheduler", "Snapshot", "stream_id"]

HEARTBEAT = mavlink2.MAVLINK_MSG_ID_HEARTBEAT
SYS_STATUS = mavlink2.MAVLINK_MSG_ID_SYS_STATUS
GPS_RAW_INT = mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT
ATTITUDE = mavlink2.MAVLINK_MSG_ID_ATTITUDE
ATTITUDE_QUATERNION = mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
LOCAL_POSITION_NED = mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED
GLOBAL_POSITION_INT = mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
GPS_GLOBAL_ORIGIN = mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN
POSITION_TARGET_LOCAL_NED = mavlink2.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED
TIMESYNC = mavlink2.MAVLINK_MSG_ID_TIMESYNC
BATTERY_STATUS = mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS
AUTOPILOT_VERSION = mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION
ALTITUDE = mavlink2.MAVLINK_MSG_ID_ALTITUDE
EXTENDED_SYS_STATE = mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
HOME_POSITION = mavlink2.MAVLINK_MSG_ID_HOME_POSITION

#: PX4's MAVLINK_MODE_ONBOARD defaults (mavlink_main.cpp), which SITL's offboard link
#: (14540 + i) runs with, as measured on PX4 SITL (docs/px4-conformance.md). Streams the
#: stub cannot encode are left out. GPS_GLOBAL_ORIGIN is configured at 1 Hz but PX4's
#: stream sends it only when the origin changes: at rest, never (the stub sends it to a
#: new partner and on request). GPS_RAW_INT comes with every GPS update, 8 Hz on SIH.
ONBOARD_RATES: dict[int, float] = {
    LOCAL_POSITION_NED: 30.0,
    ATTITUDE: 100.0,
    ATTITUDE_QUATERNION: 50.0,
    GLOBAL_POSITION_INT: 50.0,
    GPS_GLOBAL_ORIGIN: 0.0,
    ALTITUDE: 10.0,
    POSITION_TARGET_LOCAL_NED: 10.0,
    TIMESYNC: 10.0,
    SYS_STATUS: 5.0,
    EXTENDED_SYS_STATE: 5.0,
    BATTERY_STATUS: 0.5,
    HOME_POSITION: 0.5,
    HEARTBEAT: 1.0,
    GPS_RAW_INT: 8.0,
}
LIGHT_RATES: dict[int, float] = {
    **{msgid: 0.0 for msgid in ONBOARD_RATES},
    LOCAL_POSITION_NED: 20.0,
    GLOBAL_POSITION_INT: 5.0,
    ATTITUDE: 5.0,
    SYS_STATUS: 1.0,
    EXTENDED_SYS_STATE: 1.0,
    BATTERY_STATUS: 0.5,
    HOME_POSITION: 0.5,
    HEARTBEAT: 1.0,
    TIMESYNC: 1.0,
}
#: The ground-station link of PX4 SITL (``mavlink start -u 18570+i`` in
#: ``ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink``, no ``-m``: MAVLINK_MODE_NORMAL):
#: the normal-mode defaults of ``src/modules/mavlink/mavlink_main.cpp``, with the 50 Hz
#: ``mavlink stream -r 50`` overrides px4-rc.mavlink adds for five of them. Measured on
#: PX4 SITL (SIH): the same rates, and neither GPS_GLOBAL_ORIGIN (sent on change only)
#: nor TIMESYNC (not a normal-mode stream).
GCS_RATES: dict[int, float] = {
    **{msgid: 0.0 for msgid in ONBOARD_RATES},
    LOCAL_POSITION_NED: 50.0,
    ATTITUDE: 50.0,
    ATTITUDE_QUATERNION: 50.0,
    GLOBAL_POSITION_INT: 50.0,
    POSITION_TARGET_LOCAL_NED: 50.0,
    GPS_RAW_INT: 5.0,
    ALTITUDE: 1.0,
    SYS_STATUS: 1.0,
    EXTENDED_SYS_STATE: 1.0,
    BATTERY_STATUS: 0.5,
    HOME_POSITION: 0.5,
    HEARTBEAT: 1.0,
}
#: rate profiles of the API link, by name
PROFILES = {"onboard": ONBOARD_RATES, "light": LIGHT_RATES}
#: the ground-station link's rates under each profile name
GCS_PROFILES = {"onboard": GCS_RATES, "light": LIGHT_RATES}
STREAMABLE = frozenset(ONBOARD_RATES)
REQUESTABLE = frozenset({AUTOPILOT_VERSION, HOME_POSITION, *ONBOARD_RATES} - {TIMESYNC})


def stream_id(name: str) -> int:
    """Message id of a stream given by name (``LOCAL_POSITION_NED``)."""
    msgid = getattr(mavlink2, f"MAVLINK_MSG_ID_{name.upper()}", None)
    if msgid is None or msgid not in STREAMABLE:
        raise ValueError(f"not a stream the stub sends: {name}")
    return int(msgid)


class Scheduler:
    """Next-due times of every (stream, vehicle), staggered so load spreads over ticks."""

    def __init__(self, n: int, rates: dict[int, float], rng: np.random.Generator) -> None:
        self.defaults = {msgid: (1.0 / hz if hz > 0 else 0.0) for msgid, hz in rates.items()}
        self.interval = {msgid: np.full(n, period) for msgid, period in self.defaults.items()}
        # One phase per vehicle, shared by its streams: the profile's intervals are
        # multiples of each other, so slower streams ride in the datagrams of faster ones
        # (fewer datagrams), while different vehicles spread over the ticks.
        phase = rng.uniform(0.0, 0.05, n)
        self.next_due = {
            msgid: np.mod(phase, max(period, 0.01)) for msgid, period in self.defaults.items()
        }

    def set_interval(self, i: int, msgid: int, interval: float | None, now: float) -> None:
        """interval seconds; 0 = off; None = back to the profile default."""
        self.interval[msgid][i] = self.defaults[msgid] if interval is None else interval
        self.next_due[msgid][i] = now

    def due(self, now: float, active: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """Streams and the vehicles for which they are due now; advances their timers."""
        out = []
        for msgid, next_due in self.next_due.items():
            period = self.interval[msgid]
            mask = (next_due <= now) & (period > 0) & active
            if not mask.any():
                continue
            due = np.flatnonzero(mask)
            next_due[due] += period[due]
            late = due[next_due[due] <= now]
            next_due[late] = now + period[late] * 0.5  # never burst to catch up; rate caps at tick
            out.append((msgid, due))
        return out


#: SYS_STATUS sensors and controllers present, enabled and healthy (a working multicopter)
SENSORS = (
    mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink2.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink2.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink2.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink2.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink2.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink2.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | mavlink2.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink2.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink2.MAV_SYS_STATUS_AHRS
)
BATTERY_BIT = mavlink2.MAV_SYS_STATUS_SENSOR_BATTERY
PREARM_BIT = mavlink2.MAV_SYS_STATUS_PREARM_CHECK
CAPABILITIES = (
    mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)
#: PX4 v1.15.0, official release: major, minor, patch, FIRMWARE_VERSION_TYPE
PX4_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | mavlink2.FIRMWARE_VERSION_TYPE_OFFICIAL
MAVLINK_VERSION = 3  # HEARTBEAT.mavlink_version: the MAVLink 2 wire protocol's version field
#: PX4 battery warning -> BATTERY_STATUS.charge_state
CHARGE_STATE = {
    BatteryWarning.NONE: mavlink2.MAV_BATTERY_CHARGE_STATE_OK,
    BatteryWarning.LOW: mavlink2.MAV_BATTERY_CHARGE_STATE_LOW,
    BatteryWarning.CRITICAL: mavlink2.MAV_BATTERY_CHARGE_STATE_CRITICAL,
    BatteryWarning.EMERGENCY: mavlink2.MAV_BATTERY_CHARGE_STATE_EMERGENCY,
    BatteryWarning.FAILED: mavlink2.MAV_BATTERY_CHARGE_STATE_FAILED,
}
#: BATTERY_STATUS.fault_bitmask of a failed battery: bit 7, which MAVLink names
#: INCOMPATIBLE_FIRMWARE (its cell-failure bit is MAV_BATTERY_FAULT_CELL_FAIL, 4)
FAILED_BATTERY_FAULTS = mavlink2.MAV_BATTERY_FAULT_INCOMPATIBLE_FIRMWARE
UINT16_UNKNOWN = 0xFFFF  # BATTERY_STATUS.voltages: no such cell
CAPACITY_MAH = 5000


def _quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def _type_mask(pos: tuple[float, ...], vel: tuple[float, ...], acc: tuple[float, ...]) -> int:
    mask = 0
    for bit, value in enumerate((*pos, *vel, *acc)):
        if math.isnan(value):
            mask |= 1 << bit
    return mask


class Encoder:
    """Builds every telemetry message for a vehicle index; keeps the MAVLink sequence of
    each of its links (PX4 numbers every instance's frames on its own channel)."""

    def __init__(self, vehicles: list[Vehicle], origins: list[GeoPoint], links: int = 1) -> None:
        self.vehicles = vehicles
        self.origins = origins
        self.seq = [[0] * len(vehicles) for _ in range(links)]
        self.text_ids = [0] * len(vehicles)  # STATUSTEXT.id, one per text (PX4 counts from 0)
        self.signing: list[Signing | None] = [None] * len(vehicles)
        self.now = 0.0  # simulated time, for signature timestamps
        self.specs = {msgid: wire.spec(msgid) for msgid in (*ONBOARD_RATES, *REQUESTABLE)}
        self.builders: dict[int, Callable[[int, Snapshot], dict[str, Any]]] = {
            HEARTBEAT: self._heartbeat,
            SYS_STATUS: self._sys_status,
            EXTENDED_SYS_STATE: self._ext_state,
            LOCAL_POSITION_NED: self._local_position,
            GLOBAL_POSITION_INT: self._global_position,
            ATTITUDE: self._attitude,
            ATTITUDE_QUATERNION: self._attitude_q,
            ALTITUDE: self._altitude,
            POSITION_TARGET_LOCAL_NED: self._position_target,
            TIMESYNC: self._timesync,
            BATTERY_STATUS: self._battery,
            HOME_POSITION: self._home,
            GPS_GLOBAL_ORIGIN: self._origin,
            AUTOPILOT_VERSION: self._version,
            GPS_RAW_INT: self._gps_raw,
        }
        self._local_position_struct = mavlink2.MAVLink_local_position_ned_message.unpacker
        self._attitude_struct = mavlink2.MAVLink_attitude_message.unpacker
        self._global_position_struct = mavlink2.MAVLink_global_position_int_message.unpacker
        self.fast: dict[int, Callable[[int, Snapshot], bytes]] = {
            LOCAL_POSITION_NED: self._fast_local_position,
            ATTITUDE: self._fast_attitude,
            GLOBAL_POSITION_INT: self._fast_global_position,
        }

    def frame(self, i: int, name_or_id: str | int, fields: dict[str, Any], link: int = 0) -> bytes:
        """Encode one message for vehicle i with the next sequence number of its ``link``."""
        msgid = name_or_id if isinstance(name_or_id, int) else _id_of(name_or_id)
        spec = self.specs.get(msgid) or wire.spec(msgid)
        assert spec is not None
        seqs = self.seq[link]
        seq = seqs[i]
        seqs[i] = (seq + 1) & 0xFF
        cfg = self.vehicles[i].cfg
        return wire.encode(seq, cfg.sysid, cfg.compid, spec, fields, self.signing[i], self.now)

    def text_parts(self, i: int, fields: dict[str, Any]) -> list[dict[str, Any]]:
        """A STATUSTEXT as PX4 sends it: a new id per text, in chunks of 50 characters
        (the same parts go out on every link the text goes on)."""
        text_id = self.text_ids[i]
        self.text_ids[i] = (text_id + 1) & 0xFFFF
        return list(text_chunks(fields, text_id))

    def build(self, i: int, msgid: int, snap: Snapshot, link: int = 0) -> bytes:
        """The current value of stream ``msgid`` for vehicle i, framed for ``link``."""
        fast = self.fast.get(msgid)
        if fast is not None:
            seqs = self.seq[link]
            seq = seqs[i]
            seqs[i] = (seq + 1) & 0xFF
            cfg = self.vehicles[i].cfg
            spec = self.specs[msgid]
            assert spec is not None
            return wire.frame(
                seq, cfg.sysid, cfg.compid, spec, fast(i, snap), self.signing[i], snap.now
            )
        return self.frame(i, msgid, self.builders[msgid](i, snap), link)

    # Hot streams: payload packed straight in wire order (tests check them against the
    # generic field-by-name builders above).
    def _fast_local_position(self, i: int, snap: Snapshot) -> bytes:
        pos, vel = snap.pos[i], snap.vel[i]
        return wire.pack(
            self._local_position_struct,
            self._time_boot_ms(snap),
            pos[0],
            pos[1],
            pos[2],
            vel[0],
            vel[1],
            vel[2],
        )

    def _fast_attitude(self, i: int, snap: Snapshot) -> bytes:
        return wire.pack(
            self._attitude_struct,
            self._time_boot_ms(snap),
            snap.roll[i],
            snap.pitch[i],
            snap.yaw[i],
            0.0,
            0.0,
            snap.yaw_rate[i],
        )

    def _fast_global_position(self, i: int, snap: Snapshot) -> bytes:
        fields = self._global_position(i, snap)
        return wire.pack(
            self._global_position_struct,
            fields["time_boot_ms"], fields["lat"], fields["lon"], fields["alt"],
            fields["relative_alt"], fields["vx"], fields["vy"], fields["vz"], fields["hdg"],
        )  # fmt: skip

    @staticmethod
    def _time_boot_ms(snap: Snapshot) -> int:
        return int(snap.now * 1000.0) & 0xFFFFFFFF

    def _heartbeat(self, i: int, snap: Snapshot) -> dict[str, Any]:
        vehicle = self.vehicles[i]
        return {
            "type": mavlink2.MAV_TYPE_QUADROTOR,
            "autopilot": mavlink2.MAV_AUTOPILOT_PX4,
            "base_mode": vehicle.mode.base_mode(vehicle.armed, vehicle.setpoint_seen),
            "custom_mode": vehicle.mode.custom_mode,
            "system_status": vehicle.system_status,
            "mavlink_version": MAVLINK_VERSION,
        }

    def _sys_status(self, i: int, snap: Snapshot) -> dict[str, Any]:
        """Sensor bits, and PREARM_CHECK healthy exactly when arming would be accepted now.

        As ``src/modules/mavlink/streams/SYS_STATUS.hpp``: the pre-arm bit is set in
        ``health`` only (never ``present`` or ``enabled``), from the commander's can-arm
        flag for the current mode, which the very checks that refuse arming compute."""
        vehicle = self.vehicles[i]
        present = SENSORS | BATTERY_BIT
        health = SENSORS
        battery = vehicle.battery
        if vehicle.health_ok() and not battery.failed:
            health |= BATTERY_BIT
        if vehicle.arming_refusal(snap.now) is None:
            health |= PREARM_BIT
        return {
            "onboard_control_sensors_present": present,
            "onboard_control_sensors_enabled": present,
            "onboard_control_sensors_health": health,
            "load": 250,
            "voltage_battery": int(battery.voltage() * 1000),
            "current_battery": _current_ca(vehicle.armed),
            "battery_remaining": round(battery.charge * 100),
        }

    def _ext_state(self, i: int, snap: Snapshot) -> dict[str, Any]:
        return {
            "vtol_state": mavlink2.MAV_VTOL_STATE_UNDEFINED,
            "landed_state": self.vehicles[i].landed_state,
        }

    def _local_position(self, i: int, snap: Snapshot) -> dict[str, Any]:
        pos, vel = snap.pos[i], snap.vel[i]
        return {
            "time_boot_ms": self._time_boot_ms(snap),
            "x": pos[0], "y": pos[1], "z": pos[2],
            "vx": vel[0], "vy": vel[1], "vz": vel[2],
        }  # fmt: skip

    def _geo(self, i: int, snap: Snapshot) -> GeoPoint:
        pos = snap.pos[i]
        return self.origins[i].offset(pos[0], pos[1], -pos[2])

    def _global_position(self, i: int, snap: Snapshot) -> dict[str, Any]:
        position, vel = self._geo(i, snap), snap.vel[i]
        home_z = self.vehicles[i].home[2]
        hdg = math.degrees(snap.yaw[i]) % 360.0
        return {
            "time_boot_ms": self._time_boot_ms(snap),
            "lat": round(position.lat * 1e7),
            "lon": round(position.lon * 1e7),
            "alt": round(position.alt * 1000),
            "relative_alt": round((home_z - snap.pos[i][2]) * 1000),
            "vx": round(vel[0] * 100),
            "vy": round(vel[1] * 100),
            "vz": round(vel[2] * 100),
            "hdg": int(hdg * 100) % 36000,
        }

    def _attitude(self, i: int, snap: Snapshot) -> dict[str, Any]:
        return {
            "time_boot_ms": self._time_boot_ms(snap),
            "roll": snap.roll[i],
            "pitch": snap.pitch[i],
            "yaw": snap.yaw[i],
            "rollspeed": 0.0,
            "pitchspeed": 0.0,
            "yawspeed": snap.yaw_rate[i],
        }

    def _attitude_q(self, i: int, snap: Snapshot) -> dict[str, Any]:
        quaternion = _quaternion(snap.roll[i], snap.pitch[i], snap.yaw[i])
        return {
            "time_boot_ms": self._time_boot_ms(snap),
            "q1": quaternion[0], "q2": quaternion[1], "q3": quaternion[2], "q4": quaternion[3],
            "rollspeed": 0.0, "pitchspeed": 0.0, "yawspeed": snap.yaw_rate[i],
            "repr_offset_q": [0.0, 0.0, 0.0, 0.0],
        }  # fmt: skip

    def _altitude(self, i: int, snap: Snapshot) -> dict[str, Any]:
        z = snap.pos[i][2]
        amsl = self.origins[i].alt - z
        rel = self.vehicles[i].home[2] - z
        return {
            "time_usec": int(snap.now * 1e6),
            "altitude_monotonic": amsl,
            "altitude_amsl": amsl,
            "altitude_local": -z,
            "altitude_relative": rel,
            "altitude_terrain": -z,
            "bottom_clearance": -z,
        }

    def _position_target(self, i: int, snap: Snapshot) -> dict[str, Any]:
        target = self.vehicles[i].guidance
        mask = _type_mask(target.pos, target.vel, target.acc)
        if math.isnan(target.yaw):
            mask |= IGNORE_YAW
        if math.isnan(target.yaw_rate):
            mask |= IGNORE_YAW_RATE
        return {
            "time_boot_ms": self._time_boot_ms(snap),
            "coordinate_frame": FRAME_LOCAL_NED,
            "type_mask": mask,
            "x": target.pos[0], "y": target.pos[1], "z": target.pos[2],
            "vx": target.vel[0], "vy": target.vel[1], "vz": target.vel[2],
            "afx": target.acc[0], "afy": target.acc[1], "afz": target.acc[2],
            "yaw": target.yaw, "yaw_rate": target.yaw_rate,
        }  # fmt: skip

    def _timesync(self, i: int, snap: Snapshot) -> dict[str, Any]:
        return {"tc1": 0, "ts1": int(snap.now * 1e9), "target_system": 0, "target_component": 0}

    def _battery(self, i: int, snap: Snapshot) -> dict[str, Any]:
        vehicle = self.vehicles[i]
        battery = vehicle.battery
        millivolts = int(battery.voltage() * 1000)
        return {
            "id": 0,
            "battery_function": mavlink2.MAV_BATTERY_FUNCTION_ALL,
            "type": mavlink2.MAV_BATTERY_TYPE_LIPO,
            "temperature": 2500,
            "voltages": [millivolts] + [UINT16_UNKNOWN] * 9,
            "current_battery": _current_ca(vehicle.armed),
            "current_consumed": int((1.0 - battery.charge) * CAPACITY_MAH),
            "energy_consumed": -1,
            "battery_remaining": round(battery.charge * 100),
            "time_remaining": battery.time_remaining(),
            "charge_state": CHARGE_STATE[battery.level()],
            "voltages_ext": [0, 0, 0, 0],
            "mode": mavlink2.MAV_BATTERY_MODE_UNKNOWN,
            "fault_bitmask": FAILED_BATTERY_FAULTS if battery.failed else 0,
        }

    def _home(self, i: int, snap: Snapshot) -> dict[str, Any]:
        home_x, home_y, home_z = self.vehicles[i].home
        home = self.origins[i].offset(home_x, home_y, -home_z)
        return {
            "latitude": round(home.lat * 1e7),
            "longitude": round(home.lon * 1e7),
            "altitude": round(home.alt * 1000),
            "x": home_x, "y": home_y, "z": home_z,
            "q": [1.0, 0.0, 0.0, 0.0],
            "approach_x": 0.0, "approach_y": 0.0, "approach_z": 0.0,
            "time_usec": int(snap.now * 1e6),
        }  # fmt: skip

    def _origin(self, i: int, snap: Snapshot) -> dict[str, Any]:
        origin = self.origins[i]
        return {
            "latitude": round(origin.lat * 1e7),
            "longitude": round(origin.lon * 1e7),
            "altitude": round(origin.alt * 1000),
            "time_usec": int(snap.now * 1e6),
        }

    def _gps_raw(self, i: int, snap: Snapshot) -> dict[str, Any]:
        position = self._geo(i, snap)
        vel = snap.vel[i]
        return {
            "time_usec": int(snap.now * 1e6),
            "fix_type": mavlink2.GPS_FIX_TYPE_3D_FIX,
            "lat": round(position.lat * 1e7),
            "lon": round(position.lon * 1e7),
            "alt": round(position.alt * 1000),
            "eph": 80,
            "epv": 120,
            "vel": int(math.hypot(vel[0], vel[1]) * 100),
            "cog": int(math.degrees(math.atan2(vel[1], vel[0])) % 360 * 100),
            "satellites_visible": 12,
        }

    def _version(self, i: int, snap: Snapshot) -> dict[str, Any]:
        sysid = self.vehicles[i].cfg.sysid
        return {
            "capabilities": CAPABILITIES,
            "flight_sw_version": PX4_VERSION,
            "middleware_sw_version": PX4_VERSION,
            "os_sw_version": 0,
            "board_version": 0,
            "flight_custom_version": [0] * 8,
            "middleware_custom_version": [0] * 8,
            "os_custom_version": [0] * 8,
            "vendor_id": 0,
            "product_id": 0,
            "uid": 0x5354_5542_0000_0000 | sysid,
            "uid2": [0] * 18,
        }


def _current_ca(armed: bool) -> int:
    """Battery current in cA: 10 A hovering, 0.5 A on the ground."""
    return 1000 if armed else 50


_NAME_TO_ID: dict[str, int] = {}


def _id_of(name: str) -> int:
    msgid = _NAME_TO_ID.get(name)
    if msgid is None:
        msgid = _NAME_TO_ID[name] = int(getattr(mavlink2, f"MAVLINK_MSG_ID_{name}"))
    return msgid
