"""Guidance in the AUTO modes: take off, hold, land, return to launch.

A simplified ``src/modules/navigator``: where to hold or climb to, and the phase of a
return (climb to the return altitude, fly home at MPC_XY_CRUISE, descend to
RTL_DESCEND_ALT, wait RTL_LAND_DELAY, land), with the texts PX4's navigator sends. The
return altitude is PX4's (``rtl.cpp``, ``computeReturnAltitude``): RTL_RETURN_ALT above
home, lower near home inside the RTL_CONE_ANG cone, never below the current altitude. The
commander says when a mode is entered and asks each period whether a takeoff is done.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from pymavlink.dialects.v20 import common as mavlink2

from . import guidance
from .actions import Action, status_text
from .dynamics import GRAVITY, NAN, Guidance, Kin, Vec3
from .modes import Mode
from .params import ParamStore

TAKEOFF_ALT_RADIUS = 0.8  # NAV_MC_ALT_RAD: takeoff is done this close to the altitude
INFO = mavlink2.MAV_SEVERITY_INFO
RTL_ARRIVE_RADIUS = 1.0  # m from home: the return leg is done
RTL_ALT_RADIUS = 0.5  # m from a return altitude: that climb or descent is done


class RtlPhase(Enum):
    """Where a return to launch is."""

    NONE = ""
    CLIMB = "climb"
    RETURN = "return"
    DESCEND = "descend"
    LAND = "land"


@dataclass
class Navigator:
    """The AUTO modes' targets: hold point or climb target, and the return's phase."""

    params: ParamStore
    hold_target: Vec3 = (0.0, 0.0, 0.0)
    rtl_phase: RtlPhase = RtlPhase.NONE
    takeoff_z: float = NAN  # local z commanded by NAV_TAKEOFF param7, NaN = MIS_TAKEOFF_ALT
    rtl_since: float = 0.0

    @property
    def landing(self) -> bool:
        """In the final descent of a return."""
        return self.rtl_phase == RtlPhase.LAND

    origin_alt: float = 0.0  # AMSL altitude of the local origin (z = 0)
    takeoff_ramp_from: float | None = None  # when a takeoff's climb-rate ramp starts

    def start_takeoff(self, now: float, spooled_up: float, in_air: bool) -> None:
        """A takeoff from the ground waits for the motors to spool up (COM_SPOOLUP_TIME
        after arming), then ramps the climb rate over MPC_TKO_RAMP_T, as PX4's
        ``TakeoffHandling`` does; in the air it just climbs."""
        self.takeoff_ramp_from = None if in_air else max(now, spooled_up)

    def takeoff_climb_rate(self, now: float) -> float:
        """PX4's takeoff ramp: from -g / MPC_Z_VEL_P_ACC (a descent: no thrust beyond the
        hover's) up to MPC_TKO_SPEED, so the vehicle lifts off part way through it."""
        speed = self.params["MPC_TKO_SPEED"]
        ramp_from, ramp = self.takeoff_ramp_from, self.params["MPC_TKO_RAMP_T"]
        if ramp_from is None or ramp <= 0:
            return speed
        start = -GRAVITY / max(self.params["MPC_Z_VEL_P_ACC"], 0.01)
        progress = min(max((now - ramp_from) / ramp, 0.0), 1.0)
        return max(start + progress * (speed - start), 0.0)

    def set_takeoff_altitude(self, amsl: float) -> None:
        """NAV_TAKEOFF param7, an AMSL altitude (NaN: MIS_TAKEOFF_ALT above home)."""
        self.takeoff_z = self.origin_alt - amsl if math.isfinite(amsl) else NAN

    def announce_takeoff(self, out: list[Action]) -> None:
        """What PX4's takeoff says when it starts while armed, if it takes the default."""
        if not math.isfinite(self.takeoff_z):
            text = f"Using default takeoff altitude: {self.params['MIS_TAKEOFF_ALT']:.1f} m"
            out.append(status_text(INFO, text))

    def return_altitude(self, kin: Kin, home: Vec3) -> float:
        """PX4's return altitude (AMSL) for a multicopter with RTL_CONE_ANG > 0, home as
        the destination (``RTL::computeReturnAltitude``)."""
        params = self.params
        dest_alt = self.origin_alt - home[2]
        current = self.origin_alt - kin.z
        highest = dest_alt + params["RTL_RETURN_ALT"]
        dist = math.hypot(kin.x - home[0], kin.y - home[1])
        acc_rad = params["NAV_ACC_RAD"]
        if params["RTL_CONE_ANG"] <= 0:
            return max(current, highest)
        if dist <= acc_rad:
            alt = dest_alt + 2.0 * dist
        else:
            alt = highest
            if dist <= params["RTL_MIN_DIST"]:
                half_angle = math.radians(min(max(params["RTL_CONE_ANG"], 1.0), 89.0))
                alt = min(dist / math.tan(half_angle) + dest_alt, alt)
            alt = max(alt, dest_alt + 2.0 * acc_rad)
        return min(max(alt, current), highest)

    def enter(
        self,
        mode: Mode,
        kin: Kin,
        home: Vec3,
        in_air: bool,
        target: Vec3 | None = None,
        out: list[Action] | None = None,
    ) -> None:
        """Set up ``mode``: where to hold, climb to, or return from (and what PX4 says)."""
        home_z = home[2]
        self.rtl_phase = RtlPhase.NONE
        if target is not None:
            self.hold_target = target
        elif mode in (Mode.LOITER, Mode.POSCTL):
            self.hold_target = (kin.x, kin.y, kin.z if in_air else 0.0)
        elif mode == Mode.TAKEOFF:
            z = self.takeoff_z
            if not math.isfinite(z):
                z = home_z - self.params["MIS_TAKEOFF_ALT"]
            self.hold_target = (kin.x, kin.y, z)
        elif mode == Mode.LAND:
            self.hold_target = (kin.x, kin.y, 0.0)
        elif mode == Mode.RTL:
            self._enter_rtl(kin, home, in_air, out if out is not None else [])

    def _enter_rtl(self, kin: Kin, home: Vec3, in_air: bool, out: list[Action]) -> None:
        """A return: on the ground it does nothing; else climb (if below the return
        altitude), fly home, descend, land."""
        rtl_alt = self.return_altitude(kin, home)
        above = rtl_alt - (self.origin_alt - home[2])
        text = (
            f"RTL: start return at {math.ceil(rtl_alt)} m ({math.ceil(above)} m above destination)"
        )
        out.append(status_text(INFO, text))
        self.hold_target = (kin.x, kin.y, min(kin.z, self.origin_alt - rtl_alt))
        self.rtl_phase = RtlPhase.CLIMB if in_air else RtlPhase.NONE

    def takeoff_done(self, kin: Kin, left_ground: bool) -> bool:
        """The takeoff altitude is reached (the commander then holds there)."""
        if left_ground and abs(kin.z - self.hold_target[2]) <= TAKEOFF_ALT_RADIUS:
            self.takeoff_z = NAN
            return True
        return False

    def rtl_progress(self, now: float, kin: Kin, home: Vec3, out: list[Action]) -> None:
        """Move a return to its next phase when the current one is done."""
        home_x, home_y, _ = home
        if self.rtl_phase == RtlPhase.CLIMB:
            if abs(kin.z - self.hold_target[2]) < RTL_ALT_RADIUS:
                self.rtl_phase = RtlPhase.RETURN
        elif self.rtl_phase == RtlPhase.RETURN:
            if math.hypot(kin.x - home_x, kin.y - home_y) < RTL_ARRIVE_RADIUS:
                self.rtl_phase = RtlPhase.DESCEND
                self.rtl_since = now
        elif self.rtl_phase == RtlPhase.DESCEND:
            waited = now - self.rtl_since >= self.params["RTL_LAND_DELAY"]
            if kin.z >= self._descend_z(home) - RTL_ALT_RADIUS and waited:
                self.rtl_phase = RtlPhase.LAND
                out.append(status_text(INFO, "RTL: land at destination"))

    def guidance(self, mode: Mode, kin: Kin, home: Vec3, in_air: bool, now: float) -> Guidance:
        """What to fly in ``mode`` (any mode but OFFBOARD with a setpoint and POSCTL)."""
        params = self.params
        if mode == Mode.TAKEOFF:
            climb = self.takeoff_climb_rate(now)
            return guidance.limited(params, self.hold_target, max_up=climb)
        if mode == Mode.LAND:
            return self._land_here(kin)
        if mode == Mode.RTL:
            return self._rtl_guidance(kin, home)
        if not in_air and mode == Mode.LOITER:
            return Guidance()  # on the ground in hold: stay put
        return guidance.limited(params, self.hold_target)

    def _descend_z(self, home: Vec3) -> float:
        return max(self.hold_target[2], home[2] - self.params["RTL_DESCEND_ALT"])

    def _land_speed(self, kin: Kin) -> float:
        """MPC_LAND_SPEED below MPC_LAND_ALT2, MPC_Z_VEL_MAX_DN from twice that up, linear
        between; clamped at both ends as PX4's ``math::interpolate`` is, so a zero or
        negative MPC_LAND_ALT2 (an empty span) never divides."""
        altitude = -kin.z
        slow, fast = self.params["MPC_LAND_SPEED"], self.params["MPC_Z_VEL_MAX_DN"]
        slow_below = self.params["MPC_LAND_ALT2"]
        if altitude <= slow_below:
            return slow
        if altitude >= 2.0 * slow_below:
            return fast
        return slow + (fast - slow) * (altitude - slow_below) / slow_below

    def _land_here(self, kin: Kin, xy: tuple[float, float] | None = None) -> Guidance:
        x, y = (self.hold_target[0], self.hold_target[1]) if xy is None else xy
        return guidance.limited(self.params, (x, y, NAN), (NAN, NAN, self._land_speed(kin)))

    def _rtl_guidance(self, kin: Kin, home: Vec3) -> Guidance:
        home_x, home_y, _ = home
        params = self.params
        if self.rtl_phase == RtlPhase.CLIMB:
            return guidance.limited(params, self.hold_target)
        if self.rtl_phase == RtlPhase.RETURN:
            target = (home_x, home_y, self.hold_target[2])
            return guidance.limited(params, target, max_xy=params["MPC_XY_CRUISE"])
        if self.rtl_phase == RtlPhase.DESCEND:
            return guidance.limited(params, (home_x, home_y, self._descend_z(home)))
        return self._land_here(kin, (home_x, home_y))
