"""What the ground station knows of every vehicle, kept as arrays (one row per vehicle).

:meth:`FleetState.apply` folds one received MAVLink message into row ``i``; it does no
I/O and never blocks, so the receive path stays cheap. The control loop reads the arrays
directly, positions and velocities of all vehicles at once and already in the mission's
east/north frame, which keeps the control step vectorised at a thousand vehicles. How
each vehicle's own local frame is placed in the mission frame: ``docs/frames.md``.

Implausible positions. A LOCAL_POSITION_NED whose horizontal position moved further
from the last one taken than the vehicle could have flown since (``plausible_speed``
times the time between them, plus :data:`JUMP_MARGIN` for datagrams that arrive
bunched), or that reports a faster horizontal velocity, is not used: the last good
position stays, and the sample is counted (``jumps_rejected``). PX4 moves its local
position for real when its estimator resets (a GPS glitch, a new origin), and
LOCAL_POSITION_NED carries no reset counter, so a jump that persists is taken: after
:data:`JUMP_CONFIRM` consecutive samples each plausible from the one before it and none
plausible from the last good one (``jumps_accepted``). A forger interleaving with the
real vehicle never gets there: each genuine sample starts the count again.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from swarm_ctl.mavlink import px4_modes
from swarm_ctl.mavlink.clock_rate import StampLog
from swarm_ctl.mavlink.geo import MapProjection, origin_from_home, to_reference

FloatArray = np.ndarray[Any, np.dtype[np.float64]]
IntArray = np.ndarray[Any, np.dtype[np.int64]]
BoolArray = np.ndarray[Any, np.dtype[np.bool_]]

#: The SYS_STATUS sensors that must be present, enabled and healthy (MAVSDK's health check).
HEALTH_REQUIRED = (
    mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink2.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink2.MAV_SYS_STATUS_SENSOR_GPS
)
ORIGIN_UNKNOWN = 0
ORIGIN_FROM_HOME = 1  # solved from HOME_POSITION
ORIGIN_REPORTED = 2  # GPS_GLOBAL_ORIGIN: preferred, it is the projection reference itself
#: GPS_RAW_INT.satellites_visible when the receiver does not know (common.xml: "255 if
#: unknown"; pymavlink names no constant for it)
SATELLITES_UNKNOWN = 255
_TURN_STEP = 1.0  # m, central-difference step for the convergence angle
#: PX4's MPC_XY_VEL_MAX default, m/s: "absolute maximum for all velocity controlled
#: modes" (src/modules/mc_pos_control/multicopter_position_control_limits_params.yaml).
PX4_XY_VEL_MAX = 12.0
#: How many times the mission's speed limit a vehicle may still plausibly fly (wind,
#: PX4's own modes), when that is above PX4_XY_VEL_MAX.
SPEED_LIMIT_FACTOR = 2.0
JUMP_MARGIN = 2.0  # m, on top of speed × time: samples read in one burst after a stall
_AUTOPILOT = mavlink2.MAV_COMP_ID_AUTOPILOT1
JUMP_CONFIRM = 10  # consecutive consistent samples that make a jump real (1/3 s of PX4's 30 Hz)


#: How far one longer TIMESYNC round trip moves the estimate toward itself.
RTT_RISE = 0.1


def _nan(n: int, *shape: int) -> FloatArray:
    return np.full((n, *shape), np.nan)


def _convergence(frame: FloatArray) -> float:
    """γ, the mission bearing of the local north axis at an origin whose change of basis
    is ``frame``: a central difference through the exact transform (there the map is a
    rotation to ~1e-7)."""
    pair = np.stack([frame, frame], axis=-1)
    ends_n, ends_e = to_reference(pair, np.array([_TURN_STEP, -_TURN_STEP]), np.zeros(2))
    return math.atan2(ends_e[0] - ends_e[1], ends_n[0] - ends_n[1])


def _geodetic(msg: Any) -> tuple[float, float, float]:
    """Latitude, longitude (degrees) and altitude (m AMSL) of a HOME_POSITION or
    GPS_GLOBAL_ORIGIN, which carry them in 1e-7 degrees and millimetres."""
    return msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0


def _measured3(x: float, y: float, z: float) -> tuple[float, float, float]:
    """A sample's three components, ±inf made NaN: not a measurement, as NaN already
    says (spelt out: it runs for every position of every vehicle)."""
    finite = math.isfinite
    return (
        x if finite(x) else math.nan,
        y if finite(y) else math.nan,
        z if finite(z) else math.nan,
    )


def _geodetic_ok(lat: float, lon: float, alt: float) -> bool:
    """A position on the Earth: finite, latitude within ±90°, longitude within ±180°."""
    return abs(lat) <= 90.0 and abs(lon) <= 180.0 and math.isfinite(alt)


@dataclass
class FleetState:
    """Struct-of-arrays telemetry for ``n`` vehicles, mission frame (x east, y north)."""

    expected_system_ids: IntArray
    home: tuple[float, float, float]  # mission home lat, lon, alt (AMSL)
    n: int = 0
    heard_system_id: IntArray = field(init=False)  # the expected id once it sent HEARTBEAT, else 0
    heard: FloatArray = field(init=False)  # local monotonic time of the last message
    heartbeat_at: FloatArray = field(init=False)  # ... and of the autopilot's last HEARTBEAT
    boot_s: FloatArray = field(init=False)  # vehicle time (time_boot_ms) of the last stamp
    autopilot: IntArray = field(init=False)  # MAV_AUTOPILOT of the flight controller
    custom_mode: IntArray = field(init=False)
    armed: BoolArray = field(init=False)
    system_status: IntArray = field(init=False)
    landed: IntArray = field(init=False)
    local: FloatArray = field(init=False)  # NED position in the vehicle's own frame
    local_vel: FloatArray = field(init=False)  # NED velocity
    local_heard: FloatArray = field(init=False)
    origin_en: FloatArray = field(init=False)  # vehicle frame origin in the mission frame
    origin_up: FloatArray = field(init=False)
    origin_source: IntArray = field(init=False)  # ORIGIN_UNKNOWN / _FROM_HOME / _REPORTED
    frames: FloatArray = field(init=False)  # (3, 3, N) vehicle basis → mission basis
    convergence: FloatArray = field(init=False)  # mission bearing of local north, rad
    battery: FloatArray = field(init=False)  # remaining fraction
    charge_state: IntArray = field(init=False)  # MAV_BATTERY_CHARGE_STATE (0 unknown)
    sensors_ok: BoolArray = field(init=False)
    sensor_faults: IntArray = field(init=False)  # HEALTH_REQUIRED bits not all three set
    prearm_ok: BoolArray = field(init=False)
    sys_status_heard: BoolArray = field(init=False)  # a SYS_STATUS ever came
    gps_fix: IntArray = field(init=False)  # GPS_RAW_INT fix_type (GPS_FIX_TYPE), -1 unheard
    gps_satellites: IntArray = field(init=False)  # satellites visible, -1 unknown
    received: IntArray = field(init=False)
    lost: IntArray = field(init=False)
    last_seq: IntArray = field(init=False)
    rtt: FloatArray = field(init=False)  # TIMESYNC round trip, vehicle seconds
    texts: list[deque[tuple[float, int, str]]] = field(init=False)
    foreign: list[set[int]] = field(init=False)  # other system ids heard on each link
    plausible_speed: float = field(init=False)  # m/s, horizontal (see the module docstring)
    jumps_rejected: IntArray = field(init=False)  # LOCAL_POSITION_NED samples not used
    jumps_accepted: IntArray = field(init=False)  # jumps taken because they persisted
    jump_last: FloatArray = field(init=False)  # m, the last rejected sample's distance
    _candidate: FloatArray = field(init=False, repr=False)  # (N, 3) the jump being confirmed
    _candidate_at: FloatArray = field(init=False, repr=False)
    _candidate_n: IntArray = field(init=False, repr=False)
    #: (wall arrival, time_boot_ms) samples: how fast each vehicle's clock runs
    stamps: StampLog = field(init=False)
    projection: MapProjection = field(init=False)  # PX4's, around the mission home
    _turn: FloatArray = field(init=False, repr=False)  # (N, 2) cos γ, sin γ
    _origin_key: list[tuple[float, ...] | None] = field(init=False, repr=False)
    _expected: list[int] = field(init=False, repr=False)  # expected_system_ids as ints

    def __post_init__(self) -> None:
        n = self.n = len(self.expected_system_ids)
        self._expected = [int(v) for v in self.expected_system_ids]
        self.projection = MapProjection(self.home[0], self.home[1])
        self.heard_system_id = np.zeros(n, np.int64)
        self.heard = np.full(n, -math.inf)
        self.heartbeat_at = np.full(n, -math.inf)
        self.boot_s = _nan(n)
        self.autopilot = np.full(n, -1, np.int64)
        self.custom_mode = np.zeros(n, np.int64)
        self.armed = np.zeros(n, bool)
        self.system_status = np.zeros(n, np.int64)
        self.landed = np.zeros(n, np.int64)
        self.local = _nan(n, 3)
        self.local_vel = np.zeros((n, 3))
        self.local_heard = np.full(n, -math.inf)
        self.origin_en = _nan(n, 2)
        self.origin_up = _nan(n)
        self.origin_source = np.zeros(n, np.int64)
        self.frames = np.full((3, 3, n), np.nan)
        self.convergence = np.zeros(n)
        self._turn = np.tile([1.0, 0.0], (n, 1))  # unrotated until an origin is known
        self._origin_key = [None] * n
        self.battery = _nan(n)
        self.charge_state = np.zeros(n, np.int64)
        self.sensors_ok = np.zeros(n, bool)
        self.sensor_faults = np.zeros(n, np.int64)
        self.prearm_ok = np.zeros(n, bool)
        self.sys_status_heard = np.zeros(n, bool)
        self.gps_fix = np.full(n, -1, np.int64)
        self.gps_satellites = np.full(n, -1, np.int64)
        self.received = np.zeros(n, np.int64)
        self.lost = np.zeros(n, np.int64)
        self.last_seq = np.full(n, -1, np.int64)
        self.rtt = _nan(n)
        self.texts = [deque(maxlen=20) for _ in range(n)]
        self.foreign = [set() for _ in range(n)]
        self.plausible_speed = PX4_XY_VEL_MAX
        self.jumps_rejected = np.zeros(n, np.int64)
        self.jumps_accepted = np.zeros(n, np.int64)
        self.jump_last = np.zeros(n)
        self._candidate = _nan(n, 3)
        self._candidate_at = np.full(n, -math.inf)
        self._candidate_n = np.zeros(n, np.int64)
        self.stamps = StampLog(n)

    def bound_speed(self, max_speed: float) -> None:
        """Positions plausible up to ``SPEED_LIMIT_FACTOR`` × the mission's horizontal
        ``max_speed``, and never below PX4's MPC_XY_VEL_MAX."""
        self.plausible_speed = max(PX4_XY_VEL_MAX, SPEED_LIMIT_FACTOR * max_speed)

    # -- the reducer -------------------------------------------------------------------

    def apply(self, i: int, msg: Any, now: float) -> None:
        """Fold one message from vehicle row ``i`` into the state (``now``: monotonic s).

        Runs for every message of every vehicle (tens of thousands a second at 1,000
        vehicles): each header field is read once, and ids are compared as ints."""
        if msg.get_srcComponent() != _AUTOPILOT:
            return  # cameras, gimbals, companions: not the autopilot
        system_id = msg.get_srcSystem()
        if system_id != self._expected[i]:
            if msg.get_type() == "HEARTBEAT" and msg.type != mavlink2.MAV_TYPE_GCS:
                self.foreign[i].add(system_id)
            return
        self._count(i, msg.get_seq())
        self.heard[i] = now
        handler = _HANDLERS.get(msg.get_type())
        if handler is not None:
            handler(self, i, msg, now)

    def _count(self, i: int, seq: int) -> None:
        """Packet loss from MAVLink sequence gaps (the sequence wraps at 256)."""
        last = self.last_seq.item(i)
        if last >= 0:
            gap = (seq - last - 1) % 256
            if 0 < gap < 128:  # a large "gap" is a reordered or duplicated packet
                self.lost[i] += gap
        self.received[i] += 1
        self.last_seq[i] = seq

    def _heartbeat(self, i: int, msg: Any, now: float) -> None:
        if msg.type == mavlink2.MAV_TYPE_GCS:  # another ground station on the link
            return
        self.heard_system_id[i] = msg.get_srcSystem()
        self.heartbeat_at[i] = now
        self.autopilot[i] = msg.autopilot
        self.custom_mode[i] = msg.custom_mode
        self.armed[i] = bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
        self.system_status[i] = msg.system_status

    def _local_position(self, i: int, msg: Any, now: float) -> None:
        if not self._plausible(i, msg, now):
            return
        # PX4 sends NaN for what it does not know; ±inf is no measurement either
        self.local[i] = _measured3(msg.x, msg.y, msg.z)
        self.local_vel[i] = _measured3(msg.vx, msg.vy, msg.vz)
        self.local_heard[i] = now
        boot = msg.time_boot_ms / 1000.0
        self.boot_s[i] = boot
        self.stamps.add(i, time.monotonic(), boot)

    def _plausible(self, i: int, msg: Any, now: float) -> bool:
        """Take this sample? (See the module docstring.)"""
        bound = self.plausible_speed
        fast = msg.vx * msg.vx + msg.vy * msg.vy > bound * bound
        last_at = self.local_heard[i]
        if not math.isfinite(last_at):  # the first one
            jump = 0.0
        else:
            jump = math.hypot(msg.x - self.local[i, 0], msg.y - self.local[i, 1])
            if not fast and jump <= bound * (now - last_at) + JUMP_MARGIN:
                self._candidate_n[i] = 0
                return True
        if not fast and not math.isfinite(last_at):
            return True
        if fast:
            self._candidate_n[i] = 0
        elif self._candidate_n[i] > 0 and self._reachable(i, msg.x, msg.y, now):
            self._candidate_n[i] += 1
        else:
            self._candidate_n[i] = 1
        self._candidate[i] = (msg.x, msg.y, msg.z)
        self._candidate_at[i] = now
        if self._candidate_n[i] >= JUMP_CONFIRM:
            self._candidate_n[i] = 0
            self.jumps_accepted[i] += 1
            return True
        self.jumps_rejected[i] += 1
        self.jump_last[i] = jump
        return False

    def _reachable(self, i: int, x: float, y: float, now: float) -> bool:
        """Could the vehicle have flown from the jump being confirmed to (x, y)?"""
        moved = math.hypot(x - self._candidate[i, 0], y - self._candidate[i, 1])
        return moved <= self.plausible_speed * (now - self._candidate_at[i]) + JUMP_MARGIN

    def _home(self, i: int, msg: Any, now: float) -> None:
        if self.origin_source[i] == ORIGIN_REPORTED:
            return  # the origin itself is known; home is only a consequence of it
        key = (msg.latitude, msg.longitude, msg.altitude, msg.x, msg.y, msg.z)
        if key == self._origin_key[i]:
            return  # PX4 repeats HOME_POSITION unchanged (0.5 Hz): nothing to recompute
        home_lat, home_lon, home_alt = _geodetic(msg)
        lat, lon = origin_from_home(home_lat, home_lon, msg.x, msg.y)
        # local z = −(altitude − origin altitude): the origin is z metres above the home
        self._set_origin(i, lat, lon, home_alt + msg.z, ORIGIN_FROM_HOME, key)

    def _gps_origin(self, i: int, msg: Any, now: float) -> None:
        key = (msg.latitude, msg.longitude, msg.altitude)
        if key == self._origin_key[i]:
            return
        self._set_origin(i, *_geodetic(msg), ORIGIN_REPORTED, key)

    def _set_origin(
        self, i: int, lat: float, lon: float, alt: float, source: int, key: tuple[float, ...]
    ) -> None:
        """Vehicle ``i``'s EKF origin is lat/lon/alt: its frame's place in the mission."""
        self._origin_key[i] = key
        if not _geodetic_ok(lat, lon, alt):
            self._forget_origin(i)  # NaN (local position invalid) or garbage: no origin
            return
        north, east = self.projection.project(lat, lon)
        self.origin_en[i] = (east, north)
        self.origin_up[i] = alt - self.home[2]
        frame = self.projection.frame(lat, lon)
        self.frames[:, :, i] = frame
        gamma = _convergence(frame)
        self.convergence[i] = gamma
        self._turn[i] = (math.cos(gamma), math.sin(gamma))
        self.origin_source[i] = source

    def _forget_origin(self, i: int) -> None:
        """Vehicle ``i`` is not located until a usable origin arrives."""
        self.origin_en[i] = math.nan
        self.origin_up[i] = math.nan
        self.frames[:, :, i] = math.nan
        self.convergence[i] = 0.0
        self._turn[i] = (1.0, 0.0)
        self.origin_source[i] = ORIGIN_UNKNOWN

    def _sys_status(self, i: int, msg: Any, now: float) -> None:
        need = HEALTH_REQUIRED
        present = msg.onboard_control_sensors_present
        enabled = msg.onboard_control_sensors_enabled
        health = msg.onboard_control_sensors_health
        self.sensor_faults[i] = need & ~(present & enabled & health)
        self.sensors_ok[i] = self.sensor_faults[i] == 0
        self.prearm_ok[i] = bool(health & mavlink2.MAV_SYS_STATUS_PREARM_CHECK)
        self.sys_status_heard[i] = True
        self._remaining(i, msg.battery_remaining)

    def _extended(self, i: int, msg: Any, now: float) -> None:
        self.landed[i] = msg.landed_state

    def _battery(self, i: int, msg: Any, now: float) -> None:
        self.charge_state[i] = msg.charge_state
        self._remaining(i, msg.battery_remaining)

    def _remaining(self, i: int, percent: int) -> None:
        """Battery remaining from SYS_STATUS or BATTERY_STATUS, in percent: 0..100, −1
        when the autopilot does not estimate it (anything else is not a reading)."""
        if 0 <= percent <= 100:
            self.battery[i] = percent / 100.0

    def _gps_raw(self, i: int, msg: Any, now: float) -> None:
        self.gps_fix[i] = msg.fix_type
        sats = msg.satellites_visible
        self.gps_satellites[i] = -1 if sats == SATELLITES_UNKNOWN else sats

    def _statustext(self, i: int, msg: Any, now: float) -> None:
        self.texts[i].append((now, msg.severity, msg.text))

    def _timesync(self, i: int, msg: Any, now: float) -> None:
        # Our request carried ts1 = our monotonic ns; the answer echoes it with tc1 ≠ 0.
        # A sample can only be too long (a stall of ours or of the vehicle adds to it):
        # the estimate follows a shorter sample at once and a longer one by a tenth.
        if msg.tc1 != 0 and msg.ts1 > 0:
            sample = max(0.0, now - msg.ts1 / 1e9)
            old = self.rtt[i]
            self.rtt[i] = sample if not old <= sample else old + RTT_RISE * (sample - old)

    # -- derived views -----------------------------------------------------------------

    @property
    def pos(self) -> FloatArray:
        """(N, 2) east/north in the mission frame (NaN until origin and position are known):
        every vehicle's latest LOCAL_POSITION_NED x/y through its exact change of frame."""
        north, east = to_reference(self.frames, self.local[:, 0], self.local[:, 1])
        out = np.empty((self.n, 2))
        out[:, 0] = east
        out[:, 1] = north
        return out

    @property
    def vel(self) -> FloatArray:
        """(N, 2) east/north velocity, local NED turned by the convergence angle γ."""
        cos_g, sin_g = self._turn[:, 0], self._turn[:, 1]
        vn, ve = self.local_vel[:, 0], self.local_vel[:, 1]
        return np.column_stack((vn * sin_g + ve * cos_g, vn * cos_g - ve * sin_g))

    def to_local(self, v_en: FloatArray) -> FloatArray:
        """(N, 2) mission-frame east/north vectors as local NED north/east (turned by −γ).

        The inverse of the turn in :attr:`vel`, for velocity setpoints sent in each
        vehicle's LOCAL_NED frame (without it a command points γ off: 0.05° at 5 km east).
        """
        cos_g, sin_g = self._turn[:, 0], self._turn[:, 1]
        ve, vn = v_en[:, 0], v_en[:, 1]
        return np.column_stack((vn * cos_g + ve * sin_g, ve * cos_g - vn * sin_g))

    @property
    def alt(self) -> FloatArray:
        """(N,) height above the mission home."""
        return self.origin_up - self.local[:, 2]

    @property
    def located(self) -> BoolArray:
        """Vehicles whose position in the mission frame is known: origin known and the
        latest local x, y and z all finite (one NaN axis, and the position is NaN)."""
        return np.isfinite(self.origin_en[:, 0]) & np.isfinite(self.local).all(axis=1)

    def mode(self, i: int) -> str:
        """PX4 mode name of vehicle ``i``."""
        return px4_modes.mode_name(int(self.custom_mode[i]))

    def link_ok(self, now: float, timeout: float) -> BoolArray:
        """Vehicles heard within ``timeout`` seconds."""
        return (now - self.heard) <= timeout

    def loss(self) -> FloatArray:
        """Fraction of packets lost per vehicle, from sequence gaps."""
        total = self.received + self.lost
        return np.where(total > 0, self.lost / np.maximum(total, 1), 0.0)

    def failsafe(self) -> BoolArray:
        """Vehicles reporting CRITICAL or EMERGENCY (PX4's failsafe states)."""
        status = self.system_status
        return (status == mavlink2.MAV_STATE_CRITICAL) | (status == mavlink2.MAV_STATE_EMERGENCY)

    def battery_critical(self) -> BoolArray:
        """Batteries at CRITICAL or worse (emergency, failed, unhealthy)."""
        return self.charge_state >= mavlink2.MAV_BATTERY_CHARGE_STATE_CRITICAL

    def recent_text(self, i: int, since: float) -> str:
        """STATUSTEXT lines from vehicle ``i`` since ``since``, joined (for refusals)."""
        return "; ".join(text for t, _, text in self.texts[i] if t >= since)


_HANDLERS = {
    "HEARTBEAT": FleetState._heartbeat,
    "LOCAL_POSITION_NED": FleetState._local_position,
    "HOME_POSITION": FleetState._home,
    "GPS_GLOBAL_ORIGIN": FleetState._gps_origin,
    "SYS_STATUS": FleetState._sys_status,
    "EXTENDED_SYS_STATE": FleetState._extended,
    "BATTERY_STATUS": FleetState._battery,
    "GPS_RAW_INT": FleetState._gps_raw,
    "STATUSTEXT": FleetState._statustext,
    "TIMESYNC": FleetState._timesync,
}
