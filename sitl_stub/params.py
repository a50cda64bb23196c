"""The PX4 parameters the stub uses, with PX4's defaults and the PARAM protocol encoding.

PX4 transmits INT32 parameters "bytewise": the int's four bytes are sent in the float
field (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, announced in AUTOPILOT_VERSION).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

REAL32 = mavlink2.MAV_PARAM_TYPE_REAL32
INT32 = mavlink2.MAV_PARAM_TYPE_INT32


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name, type and PX4 default (SITL defaults where SITL overrides)."""

    name: str
    type: int
    default: float
    doc: str


SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("COM_OF_LOSS_T", REAL32, 1.0, "offboard setpoint timeout, s"),
    ParamSpec(
        "COM_OBL_RC_ACT", INT32, 0, "offboard loss action: 0 pos,1 alt,2 man,3 RTL,4 land,5 hold"
    ),
    ParamSpec("COM_FAIL_ACT_T", REAL32, 5.0, "hold time before a failsafe action, s"),
    ParamSpec("COM_DISARM_LAND", REAL32, 2.0, "auto-disarm after landing, s"),
    ParamSpec("COM_DISARM_PRFLT", REAL32, 10.0, "auto-disarm after arming without takeoff, s"),
    ParamSpec("COM_DL_LOSS_T", INT32, 10, "GCS heartbeat timeout, s"),
    ParamSpec("COM_RC_LOSS_T", REAL32, 1.0, "manual control timeout, s"),
    ParamSpec(
        "NAV_DLL_ACT",
        INT32,
        2,
        "GCS loss action: 0 off,1 hold,2 RTL,3 land (2 as Gazebo SITL airframes; PX4, SIH: 0)",
    ),
    ParamSpec("MIS_TAKEOFF_ALT", REAL32, 2.5, "takeoff altitude above home, m"),
    ParamSpec("MPC_XY_VEL_MAX", REAL32, 12.0, "horizontal speed limit, m/s"),
    ParamSpec("MPC_XY_CRUISE", REAL32, 5.0, "auto-mode horizontal speed, m/s"),
    ParamSpec("MPC_Z_VEL_MAX_UP", REAL32, 3.0, "climb rate limit, m/s"),
    ParamSpec("MPC_Z_VEL_MAX_DN", REAL32, 1.5, "descent rate limit, m/s"),
    ParamSpec("MPC_ACC_HOR_MAX", REAL32, 5.0, "horizontal acceleration limit, m/s²"),
    ParamSpec("MPC_ACC_UP_MAX", REAL32, 4.0, "upward acceleration limit, m/s²"),
    ParamSpec("MPC_ACC_DOWN_MAX", REAL32, 3.0, "downward acceleration limit, m/s²"),
    ParamSpec("MPC_TKO_SPEED", REAL32, 1.5, "takeoff climb rate, m/s"),
    ParamSpec("MPC_TKO_RAMP_T", REAL32, 3.0, "takeoff climb-rate ramp time, s"),
    ParamSpec("MPC_Z_VEL_P_ACC", REAL32, 4.0, "vertical velocity gain: the takeoff ramp's start"),
    ParamSpec("COM_SPOOLUP_TIME", REAL32, 1.0, "motor spool-up time after arming, s"),
    ParamSpec("MPC_LAND_SPEED", REAL32, 0.7, "final landing descent rate, m/s"),
    ParamSpec("MPC_LAND_ALT2", REAL32, 5.0, "below this, land at MPC_LAND_SPEED, m"),
    ParamSpec("RTL_RETURN_ALT", REAL32, 30.0, "RTL return altitude above home, m"),
    ParamSpec("RTL_DESCEND_ALT", REAL32, 10.0, "RTL loiter altitude before landing, m"),
    ParamSpec("RTL_LAND_DELAY", REAL32, 0.0, "RTL hover time at descend altitude, s"),
    ParamSpec("RTL_CONE_ANG", INT32, 45, "RTL cone half angle, deg: lower return near home"),
    ParamSpec("RTL_MIN_DIST", REAL32, 10.0, "RTL: within this of home, the cone applies, m"),
    ParamSpec("NAV_ACC_RAD", REAL32, 2.0, "acceptance radius (multicopter default), m"),
    ParamSpec(
        "COM_LOW_BAT_ACT",
        INT32,
        3,
        "battery action (SITL sets 3): 0 warn, 2 land, 3 RTL at critical, land at emergency",
    ),
    ParamSpec("BAT_LOW_THR", REAL32, 0.15, "low battery warning level"),
    ParamSpec("BAT_CRIT_THR", REAL32, 0.07, "critical battery level"),
    ParamSpec("BAT_EMERGEN_THR", REAL32, 0.05, "emergency battery level"),
    ParamSpec("MAV_SYS_ID", INT32, 1, "system id"),
    ParamSpec("SYS_AUTOSTART", INT32, 10040, "airframe"),
)
_BY_NAME = {s.name: i for i, s in enumerate(SPECS)}


def encode(spec: ParamSpec, value: float) -> float:
    """The float to put in PARAM_VALUE.param_value (bytewise for INT32, as PX4 does)."""
    if spec.type == INT32:
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
    return float(value)


def decode(spec: ParamSpec, wire_value: float) -> float:
    """Inverse of encode for PARAM_SET."""
    if spec.type == INT32:
        return float(struct.unpack("<i", struct.pack("<f", wire_value))[0])
    return float(wire_value)


class ParamStore:
    """One vehicle's parameter values (PX4 defaults, overridable per vehicle)."""

    def __init__(self, overrides: dict[str, float] | None = None) -> None:
        self.values: list[float] = [float(s.default) for s in SPECS]
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def __getitem__(self, name: str) -> float:
        return self.values[_BY_NAME[name]]

    def index(self, name: str) -> int | None:
        """Index of a parameter by name, None if the stub does not know it."""
        return _BY_NAME.get(name)

    def set(self, name: str, value: float) -> None:
        """Set by name; INT32 parameters are rounded to integers."""
        spec = SPECS[_BY_NAME[name]]
        self.values[_BY_NAME[name]] = float(int(value)) if spec.type == INT32 else float(value)

    def __len__(self) -> int:
        return len(SPECS)
