"""The conformance checks: what a ground station sees the vehicle do, the same script
against the stub and against PX4.

Each check is a small async function of the :class:`~tests.conformance.client.Client`
that returns its observations, ``{what: value}``: a command's reply (every COMMAND_ACK
and STATUSTEXT it brought), the mode and state in the next HEARTBEAT, a parameter's echo,
a measured rate or delay (:class:`Measured`, compared with a tolerance). The checks run
in the order of :data:`CHECKS` on one vehicle; each starts from the rest state
(:func:`rest`: disarmed, on the ground, AUTO.LOITER, default parameters) and leaves it
so. The first one needs a vehicle that has never heard a GCS heartbeat.
"""

from __future__ import annotations

import asyncio
import math
import re
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from tests.conformance.client import (
    ARMED_FLAG,
    NAN,
    REPLY_WINDOW,
    Client,
    Received,
    float_as_int,
    mode_name,
    rate,
)

INT32 = mavlink2.MAV_PARAM_TYPE_INT32
REAL32 = mavlink2.MAV_PARAM_TYPE_REAL32
ARM = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM

# PX4 custom main modes and AUTO sub modes (DO_SET_MODE param2, param3)
MANUAL, ALTCTL, POSCTL, AUTO, ACRO, OFFBOARD, STAB = 1, 2, 3, 4, 5, 6, 7
READY, TAKEOFF, LOITER, MISSION, RTL, LAND = 1, 2, 3, 4, 5, 6
READY_TIMEOUT = 60.0  # s from the first datagram until the vehicle is healthy (PX4's EKF)


@dataclass(frozen=True)
class Measured:
    """A measured number, equal to another within the larger of their tolerances; or,
    where PX4 itself varies more than that from run to run, when both lie in ``band``."""

    value: float
    tol: float
    unit: str = ""
    band: tuple[float, float] | None = None

    def matches(self, other: object) -> bool:
        if not isinstance(other, Measured):
            return False
        if math.isnan(self.value) or math.isnan(other.value):
            return math.isnan(self.value) and math.isnan(other.value)
        if self.band is not None:
            lo, hi = self.band
            return lo <= self.value <= hi and lo <= other.value <= hi
        return abs(self.value - other.value) <= max(self.tol, other.tol)

    def __str__(self) -> str:
        digits = 2 if abs(self.value) < 10 else 1
        unit = f" {self.unit}" if self.unit else ""
        if self.band is not None:
            return f"{self.value:.{digits}f}{unit} (in {self.band[0]:g}–{self.band[1]:g})"
        return f"{self.value:.{digits}f}{unit} (±{self.tol:.2g})"


NUMBER = re.compile(r"-?\d+(?:\.\d+)?")


@dataclass(frozen=True)
class Said:
    """STATUSTEXTs in order; equal to others when the words are the same and every number
    in them is within ``tol`` (PX4 puts measured altitudes in some)."""

    texts: tuple[str, ...]
    tol: float = 1.0

    def words(self) -> tuple[str, ...]:
        return tuple(NUMBER.sub("#", t) for t in self.texts)

    def numbers(self) -> list[float]:
        return [float(n) for t in self.texts for n in NUMBER.findall(t)]

    def matches(self, other: object) -> bool:
        if not isinstance(other, Said) or self.words() != other.words():
            return False
        pairs = zip(self.numbers(), other.numbers(), strict=True)
        return all(abs(a - b) <= max(self.tol, other.tol) for a, b in pairs)

    def __str__(self) -> str:
        return " → ".join(f"“{t}”" for t in self.texts) if self.texts else "—"


def said(c: Client, since: float, tol: float = 1.0) -> Said:
    """The STATUSTEXTs since wall time ``since`` (numbers in them within ``tol``)."""
    return Said(tuple(x.text for x in c.texts_after(since)), tol)


#: PX4's EKF altitude on SIH wanders by up to 3 m on the ground (the return altitude its
#: navigator names for a vehicle at rest next to home read 489 to 491 m, home 488 m):
#: the altitudes in its texts match within that
ALTITUDE_TEXT_TOL = 3.5
SETTLE = 3.0  # s after a mode change for the hover and the landed state to settle
#: s from NAV_LAND at the 2.5 m hover until ON_GROUND. PX4's land detector on SIH takes
#: from 2.5 to 9 s after touchdown, its EKF's vertical speed settling (7.6 to 13.0 s over
#: five runs): the stub and PX4 must both land within this
LANDING_BAND = (5.0, 16.0)
#: s from NAV_TAKEOFF until AUTO.LOITER: 5.6 to 7.6 s on PX4 over six runs (spool-up, the
#: climb-rate ramp, then a climb its velocity loop follows late), 4 to 5.5 s on the stub
TAKEOFF_BAND = (4.0, 9.5)
#: m climbed, in the vehicle's own local frame, from the ground to the hover after the
#: takeoff (MIS_TAKEOFF_ALT 2.5 m). PX4's height above home (GLOBAL_POSITION_INT) is no
#: use here: on SIH it read 1.2 to 3.6 m over eight runs, its home altitude taken from an
#: estimate that wanders
CLIMB_TOL = 0.5


Value = str | int | float | bool | None | Measured | Said | tuple[Any, ...]
Observations = dict[str, Value]


def same(a: Value, b: Value) -> bool:
    """Two observations agree: measured ones within tolerance, the rest exactly."""
    if isinstance(a, Measured | Said):
        return a.matches(b)
    return a == b


def render(value: Value) -> str:
    """An observation as the conformance table shows it."""
    if isinstance(value, tuple):
        return " → ".join(render(v) for v in value) if value else "—"
    if value is None:
        return "—"
    return str(value)


# ---------------------------------------------------------------------- vehicle state
def state_text(hb: Any) -> str:
    """A HEARTBEAT as the table shows it: mode, base_mode, system_status."""
    status = mavlink2.enums["MAV_STATE"][hb.system_status].name.removeprefix("MAV_STATE_")
    armed = " armed" if hb.base_mode & ARMED_FLAG else ""
    return f"{mode_name(hb.custom_mode)}{armed} base {hb.base_mode} {status}"


def is_armed(hb: Any) -> bool:
    return bool(hb.base_mode & ARMED_FLAG)


async def wait_ready(c: Client) -> None:
    """Until the vehicle is what MAVSDK calls healthy: a heartbeat, a global position,
    a home position, and gyro, accelerometer, magnetometer and GPS healthy."""
    needed = (
        mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO
        | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | mavlink2.MAV_SYS_STATUS_SENSOR_3D_MAG
        | mavlink2.MAV_SYS_STATUS_SENSOR_GPS
    )
    for kind in ("HEARTBEAT", "GLOBAL_POSITION_INT", "HOME_POSITION"):
        got = await c.wait_kind(kind, READY_TIMEOUT, since=0)
        assert got is not None, f"no {kind} from the vehicle"
    healthy = await c.wait(
        lambda r: (
            r.kind == "SYS_STATUS" and r.msg.onboard_control_sensors_health & needed == needed
        ),
        READY_TIMEOUT,
    )
    assert healthy is not None, "the vehicle's sensors never became healthy"


async def armable(c: Client, timeout: float = 30.0) -> None:
    """Until SYS_STATUS says the vehicle may be armed (PX4's EKF settles after its GPS)."""
    got = await c.wait(
        lambda r: (
            r.kind == "SYS_STATUS"
            and bool(r.msg.onboard_control_sensors_health & mavlink2.MAV_SYS_STATUS_PREARM_CHECK)
        ),
        timeout,
    )
    assert got is not None, "the vehicle never became armable"


async def mode_after(c: Client) -> str:
    """The state in the heartbeat after the next one (the next may predate the change)."""
    await c.state()
    return state_text(await c.state())


async def rest(c: Client) -> None:
    """Back to the rest state: on the ground, disarmed, in AUTO.LOITER, no setpoints."""
    hb = await c.state()
    if is_armed(hb):
        if await landed(c) is False:
            await c.command(mavlink2.MAV_CMD_NAV_LAND)
            await until_disarmed(c, 60.0)
        else:
            await c.arm(False)
    await c.set_mode(AUTO, LOITER)
    got = await c.heartbeat_where(
        lambda m: not is_armed(m) and mode_name(m.custom_mode) == "AUTO.LOITER", 5.0
    )
    assert got is not None, "the vehicle did not come back to rest"


async def landed(c: Client) -> bool | None:
    """EXTENDED_SYS_STATE's landed state is ON_GROUND (None: no such message)."""
    got = await c.wait_kind("EXTENDED_SYS_STATE", 2.0)
    if got is None:
        return None
    return bool(got.msg.landed_state == mavlink2.MAV_LANDED_STATE_ON_GROUND)


async def until_disarmed(c: Client, timeout: float) -> Received | None:
    return await c.heartbeat_where(lambda m: not is_armed(m), timeout)


def landed_name(state: int) -> str:
    return str(mavlink2.enums["MAV_LANDED_STATE"][state].name).removeprefix("MAV_LANDED_STATE_")


def distinct(values: list[str]) -> tuple[str, ...]:
    """Consecutive duplicates dropped: the sequence of states a vehicle went through."""
    out: list[str] = []
    for v in values:
        if not out or out[-1] != v:
            out.append(v)
    return tuple(out)


def modes_seen(items: list[Received]) -> tuple[str, ...]:
    return distinct([mode_name(r.msg.custom_mode) for r in items if r.kind == "HEARTBEAT"])


def landed_from(c: Client, start: int) -> tuple[str, ...]:
    """The landed states from the one in force at ``start`` (PX4 reports a change up to
    its 5 Hz period late) to now."""
    states = [landed_name(r.msg.landed_state) for r in c.received if r.kind == "EXTENDED_SYS_STATE"]
    before = sum(1 for r in c.received[:start] if r.kind == "EXTENDED_SYS_STATE")
    return distinct(states[max(before - 1, 0) :])


async def local_z(c: Client, seconds: float = 1.0) -> float:
    """The vehicle's local z (NED, m), averaged over LOCAL_POSITION_NED for ``seconds``."""
    zs = [r.msg.z for r in await c.collect(seconds) if r.kind == "LOCAL_POSITION_NED"]
    assert zs, "no LOCAL_POSITION_NED from the vehicle"
    return float(sum(zs) / len(zs))


# ---------------------------------------------------------------------- checks
async def prearm_and_gcs(c: Client) -> Observations:
    """What changes when a GCS heartbeat arrives: the SYS_STATUS prearm bit, with PX4's
    default NAV_DLL_ACT and with NAV_DLL_ACT 2 (a GCS required), and whether STATUSTEXTs
    reach a link that has not heard one. Needs a vehicle that never heard a GCS."""
    out: Observations = {}
    await armable_or_not(c)
    out["prearm bit, no GCS heartbeat yet, default NAV_DLL_ACT"] = await settled_prearm(c)
    reply = await c.set_mode(99)
    out["refused DO_SET_MODE, no GCS heartbeat yet"] = str(reply)
    default_dll = await c.param_value("NAV_DLL_ACT")
    await c.param_set("NAV_DLL_ACT", 2, INT32)
    out["prearm bit, no GCS heartbeat yet, NAV_DLL_ACT 2"] = await settled_prearm(c)
    reply = await c.arm()
    out["arm, no GCS heartbeat yet, NAV_DLL_ACT 2"] = str(reply)
    t0 = time.monotonic()
    c.start_heartbeats()
    got = await c.wait(
        lambda r: (
            r.kind == "SYS_STATUS"
            and bool(r.msg.onboard_control_sensors_health & mavlink2.MAV_SYS_STATUS_PREARM_CHECK)
        ),
        5.0,
    )
    out["prearm bit after the first GCS heartbeat, NAV_DLL_ACT 2"] = got is not None
    if got is not None:
        out["prearm bit set after the first GCS heartbeat"] = Measured(got.t - t0, 0.5, "s")
    await c.param_set("NAV_DLL_ACT", default_dll if default_dll is not None else 0, INT32)
    return out


async def armable_or_not(c: Client) -> None:
    """Give PX4's estimator time to settle before the prearm bit is judged: until the
    bit is set or 15 s have passed (a vehicle that needs a GCS never sets it)."""
    await c.wait(
        lambda r: (
            r.kind == "SYS_STATUS"
            and bool(r.msg.onboard_control_sensors_health & mavlink2.MAV_SYS_STATUS_PREARM_CHECK)
        ),
        15.0,
    )


async def settled_prearm(c: Client) -> bool:
    """The prearm bit over the next two seconds of SYS_STATUS (the majority of them)."""
    items = [r for r in await c.collect(2.0) if r.kind == "SYS_STATUS"]
    bits = [bool(r.msg.onboard_control_sensors_health & mavlink2.MAV_SYS_STATUS_PREARM_CHECK)
            for r in items]  # fmt: skip
    return sum(bits) * 2 > len(bits)


async def heartbeat(c: Client) -> Observations:
    """The vehicle's HEARTBEAT at rest."""
    hb = await c.state()
    return {
        "type": mavlink2.enums["MAV_TYPE"][hb.type].name,
        "autopilot": mavlink2.enums["MAV_AUTOPILOT"][hb.autopilot].name,
        "state at rest": state_text(hb),
        "mavlink_version": hb.mavlink_version,
    }


#: parameters whose defaults the stub imitates (MAV_SYS_ID differs by instance)
DEFAULTS = (
    "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_FAIL_ACT_T", "COM_DISARM_LAND", "COM_DISARM_PRFLT",
    "COM_DL_LOSS_T", "COM_RC_LOSS_T", "NAV_DLL_ACT", "MIS_TAKEOFF_ALT", "MPC_XY_VEL_MAX",
    "MPC_XY_CRUISE", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN", "MPC_ACC_HOR_MAX", "MPC_ACC_UP_MAX",
    "MPC_ACC_DOWN_MAX", "MPC_TKO_SPEED", "MPC_LAND_SPEED", "MPC_LAND_ALT2", "RTL_RETURN_ALT",
    "RTL_DESCEND_ALT", "RTL_LAND_DELAY", "COM_LOW_BAT_ACT", "BAT_LOW_THR", "BAT_CRIT_THR",
    "BAT_EMERGEN_THR", "SYS_AUTOSTART", "RTL_CONE_ANG", "RTL_MIN_DIST", "NAV_ACC_RAD",
    "MPC_TKO_RAMP_T", "COM_SPOOLUP_TIME", "MPC_Z_VEL_P_ACC",
)  # fmt: skip


async def param_defaults(c: Client) -> Observations:
    """The value of each parameter the stub knows, as PARAM_REQUEST_READ reports it."""
    out: Observations = {}
    for name in DEFAULTS:
        value = await c.param_value(name)
        out[name] = None if value is None else float(f"{value:.4g}")
    return out


def echo_text(echoes: list[Any]) -> str:
    """PARAM_VALUE echoes of one PARAM_SET: how many, and the value and type each held."""
    if not echoes:
        return "no PARAM_VALUE"
    parts = []
    for m in echoes:
        kind = "INT32" if m.param_type == INT32 else "REAL32" if m.param_type == REAL32 else "?"
        value = float_as_int(m.param_value) if m.param_type == INT32 else m.param_value
        parts.append(f"{value:g} {kind}")
    return f"{len(echoes)}× " + ", ".join(parts)


async def param_set(c: Client) -> Observations:
    """PARAM_SET's echo and what it stores: a change, the same value again, values outside
    the parameter's documented range (the paper missions' MPC_ACC_HOR_MAX 50), the wrong
    type, an unknown name, another system."""
    out: Observations = {}
    out["MPC_XY_CRUISE 4 (a change)"] = echo_text(await c.param_set("MPC_XY_CRUISE", 4.0))
    out["MPC_XY_CRUISE 4 again"] = echo_text(await c.param_set("MPC_XY_CRUISE", 4.0))
    await c.param_set("MPC_XY_CRUISE", 5.0)
    out["MPC_ACC_HOR_MAX 50 (range 2..15)"] = echo_text(await c.param_set("MPC_ACC_HOR_MAX", 50.0))
    out["MPC_ACC_HOR_MAX read back"] = await c.param_value("MPC_ACC_HOR_MAX")
    out["MPC_ACC_HOR_MAX -1"] = echo_text(await c.param_set("MPC_ACC_HOR_MAX", -1.0))
    await c.param_set("MPC_ACC_HOR_MAX", 5.0)
    out["COM_OBL_RC_ACT 4 sent as REAL32 (an INT32)"] = echo_text(
        await c.param_set("COM_OBL_RC_ACT", 4.0, REAL32)
    )
    out["COM_OBL_RC_ACT after it"] = await c.param_value("COM_OBL_RC_ACT")
    t0 = time.monotonic()
    out["unknown name"] = echo_text(await c.param_set("NO_SUCH_PARAM", 1.0))
    out["unknown name, STATUSTEXT"] = said(c, t0)
    out["COM_OBL_RC_ACT 4 for system 99"] = echo_text(
        await c.param_set("COM_OBL_RC_ACT", 4, INT32, target=(99, 1))
    )
    out["COM_OBL_RC_ACT 4 for component 5"] = echo_text(
        await c.param_set("COM_OBL_RC_ACT", 4, INT32, target=(c.sysid, 5))
    )
    out["COM_OBL_RC_ACT after those"] = await c.param_value("COM_OBL_RC_ACT")
    return out


#: (label, main, sub) of DO_SET_MODE requests tried on the ground
MODES = (
    ("POSCTL", POSCTL, 0), ("ALTCTL", ALTCTL, 0), ("MANUAL", MANUAL, 0), ("STAB", STAB, 0),
    ("ACRO", ACRO, 0), ("AUTO.MISSION", AUTO, MISSION), ("OFFBOARD", OFFBOARD, 0),
    ("AUTO.RTL", AUTO, RTL), ("AUTO.LAND", AUTO, LAND), ("AUTO.TAKEOFF", AUTO, TAKEOFF),
    ("AUTO.LOITER", AUTO, LOITER), ("AUTO.READY", AUTO, READY), ("main mode 99", 99, 0),
)  # fmt: skip


async def modes_on_ground(c: Client) -> Observations:
    """DO_SET_MODE to each mode while disarmed on the ground: the reply, then the state."""
    out: Observations = {}
    for label, main, sub in MODES:
        reply = await c.set_mode(main, sub)
        out[f"{label}: reply"] = str(reply)
        out[f"{label}: then"] = await mode_after(c)
        await c.set_mode(AUTO, LOITER)
    reply = await c.set_mode(AUTO, LOITER, base=0)
    out["AUTO.LOITER without CUSTOM_MODE_ENABLED: reply"] = str(reply)
    return out


async def arming(c: Client) -> Observations:
    """Arm and disarm on the ground, in AUTO.LOITER and in the modes PX4 cannot arm in."""
    out: Observations = {}
    out["arm in AUTO.LOITER"] = str(await c.arm())
    out["then"] = await mode_after(c)
    out["arm again"] = str(await c.arm())
    out["disarm"] = str(await c.arm(False))
    out["disarm again"] = str(await c.arm(False))
    for label, main, sub in (
        ("POSCTL", POSCTL, 0),
        ("AUTO.MISSION", AUTO, MISSION),
        ("OFFBOARD, no setpoints", OFFBOARD, 0),
        ("AUTO.LAND", AUTO, LAND),
        ("AUTO.RTL", AUTO, RTL),
    ):
        await c.set_mode(main, sub)
        out[f"arm in {label}"] = str(await c.arm())
        await c.arm(False)
    await c.set_mode(POSCTL)
    out["forced arm in POSCTL"] = str(await c.arm(force=True))
    out["forced arm, then"] = await mode_after(c)
    out["disarm after it"] = str(await c.arm(False))
    return out


async def commands(c: Client) -> Observations:
    """Commands PX4 does not know or cannot carry out, and the AUTO commands on the
    ground while disarmed."""
    out: Observations = {}
    out["unknown command 31000"] = str(await c.command(31000))
    out["NAV_LAND, disarmed"] = str(await c.command(mavlink2.MAV_CMD_NAV_LAND))
    out["NAV_LAND, then"] = await mode_after(c)
    await c.set_mode(AUTO, LOITER)
    out["NAV_RETURN_TO_LAUNCH, disarmed"] = str(
        await c.command(mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    )
    out["NAV_RETURN_TO_LAUNCH, then"] = await mode_after(c)
    await c.set_mode(AUTO, LOITER)
    out["NAV_TAKEOFF (NaN: defaults), disarmed"] = str(
        await c.command(mavlink2.MAV_CMD_NAV_TAKEOFF, NAN, 0, 0, NAN, NAN, NAN, NAN)
    )
    out["NAV_TAKEOFF, then"] = await mode_after(c)
    return out


async def command_targets(c: Client) -> Observations:
    """Whom a command must name: another system or component, or everyone (0)."""
    out: Observations = {}
    out["arm, target system 99"] = str(await c.arm_to((99, 1)))
    out["arm, target component 5"] = str(await c.arm_to((c.sysid, 5)))
    out["arm, target component 0 (all)"] = str(await c.arm_to((c.sysid, 0)))
    await c.arm(False)
    out["arm, target system 0 (broadcast)"] = str(await c.arm_to((0, 0)))
    out["broadcast arm, then"] = await mode_after(c)
    await c.arm(False)
    caps = mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
    out["REQUEST_AUTOPILOT_CAPABILITIES, target 0"] = str(await c.command(caps, 1, target=(0, 0)))
    out["REQUEST_AUTOPILOT_CAPABILITIES, target 99"] = str(await c.command(caps, 1, target=(99, 0)))
    return out


async def offboard_proof(c: Client, label: str, **setpoint: Any) -> str:
    """Whether 0.5 s of these setpoints count as offboard proof of life: arming in
    OFFBOARD is refused without one."""
    await c.set_mode(OFFBOARD)
    await c.stream_setpoints(0.5, **setpoint)
    reply = await c.arm()
    if await c.heartbeat_where(is_armed, 1.2) is not None:
        await c.arm(False)
    await c.set_mode(AUTO, LOITER)
    await asyncio.sleep(1.2)  # the proof of life expires (COM_OF_LOSS_T = 1 s)
    return str(reply)


async def setpoint_rules(c: Client) -> Observations:
    """Which SET_POSITION_TARGET_LOCAL_NED count as offboard proof of life."""
    out: Observations = {}
    cases: tuple[tuple[str, dict[str, Any]], ...] = (
        ("velocity, LOCAL_NED, this vehicle", {}),
        ("target system 99", {"target": (99, 1)}),
        ("target 0/0 (broadcast)", {"target": (0, 0)}),
        ("target component 5", {"target": (c.sysid, 5)}),
        ("frame GLOBAL_RELATIVE_ALT_INT", {"frame": mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}),
        ("frame BODY_NED", {"frame": mavlink2.MAV_FRAME_BODY_NED}),
        ("every field ignored", {"mask": 0xFFF}),
    )
    for label, kwargs in cases:
        out[f"arm in OFFBOARD after {label}"] = await offboard_proof(c, label, **kwargs)
    return out


#: streams compared on the API link (PX4's onboard profile; the stub's streams)
STREAMS = (
    "HEARTBEAT", "SYS_STATUS", "EXTENDED_SYS_STATE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
    "ATTITUDE", "ATTITUDE_QUATERNION", "ALTITUDE", "POSITION_TARGET_LOCAL_NED", "TIMESYNC",
    "BATTERY_STATUS", "HOME_POSITION", "GPS_GLOBAL_ORIGIN", "GPS_RAW_INT",
)  # fmt: skip
RATE_WINDOW = 6.0  # s


def measured_rate(items: list[Received], kind: str, seconds: float) -> Measured:
    hz = rate((r for r in items if r.kind == kind), seconds)
    return Measured(round(hz, 2), max(0.15 * hz, 1.5 / seconds), "Hz")


async def stream_rates(c: Client) -> Observations:
    """Each stream's rate on the API link at rest, and the streams only one target sends."""
    items = await c.collect(RATE_WINDOW)
    out: Observations = {name: measured_rate(items, name, RATE_WINDOW) for name in STREAMS}
    sent = {r.kind for r in items}
    out["other messages sent"] = tuple(sorted(sent - set(STREAMS) - {"STATUSTEXT"}))
    return out


async def message_interval(c: Client) -> Observations:
    """SET_MESSAGE_INTERVAL: a new rate, off, back to the default, an unknown message."""
    out: Observations = {}
    cmd, lpn = mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    window = 3.0
    for label, interval in (("10 Hz", 100_000), ("off (-1)", -1), ("default (0)", 0)):
        out[f"LOCAL_POSITION_NED {label}"] = str(await c.command(cmd, lpn, interval))
        await asyncio.sleep(0.5)  # the new rate settles
        items = await c.collect(window)
        out[f"LOCAL_POSITION_NED {label}, rate"] = measured_rate(
            items, "LOCAL_POSITION_NED", window
        )
    out["unknown message 9999"] = str(await c.command(cmd, 9999, 100_000))
    out["HEARTBEAT 10 Hz"] = str(await c.command(cmd, mavlink2.MAVLINK_MSG_ID_HEARTBEAT, 100_000))
    items = await c.collect(window)
    out["HEARTBEAT 10 Hz, rate"] = measured_rate(items, "HEARTBEAT", window)
    await c.command(cmd, mavlink2.MAVLINK_MSG_ID_HEARTBEAT, 0)
    return out


async def request_message(c: Client) -> Observations:
    """MAV_CMD_REQUEST_MESSAGE: the reply and whether the message came."""
    out: Observations = {}
    cmd = mavlink2.MAV_CMD_REQUEST_MESSAGE
    for name in ("AUTOPILOT_VERSION", "HOME_POSITION", "GPS_GLOBAL_ORIGIN", "EXTENDED_SYS_STATE"):
        msgid = getattr(mavlink2, f"MAVLINK_MSG_ID_{name}")
        start = c.mark()
        out[name] = str(await c.command(cmd, msgid))
        out[f"{name} arrived"] = await c.wait_kind(name, 1.5, start) is not None
    out["unknown message 9999"] = str(await c.command(cmd, 9999))
    return out


async def take_off(c: Client, out: Observations) -> None:
    """Arm and NAV_TAKEOFF with MAVSDK's parameters; what happens until AUTO.LOITER."""
    await armable(c)
    ground_z = await local_z(c)
    out["arm"] = str(await c.arm())
    start, t0 = c.mark(), time.monotonic()
    reply = await c.command(mavlink2.MAV_CMD_NAV_TAKEOFF, NAN, 0, 0, NAN, NAN, NAN, NAN)
    out["NAV_TAKEOFF"] = str(reply)
    got = await c.wait(
        lambda r: r.kind == "HEARTBEAT" and mode_name(r.msg.custom_mode) == "AUTO.LOITER",
        30.0,
        since=start,
    )
    assert got is not None, "the takeoff did not end in AUTO.LOITER"
    out["modes during takeoff"] = modes_seen(c.since(start))
    out["takeoff until AUTO.LOITER"] = Measured(round(got.t - t0, 2), 0.0, "s", TAKEOFF_BAND)
    await asyncio.sleep(SETTLE)  # the hover settles: an observation window
    out["landed states during takeoff"] = landed_from(c, start)
    climb = ground_z - await local_z(c)
    out["climb from the ground to the hover"] = Measured(round(climb, 2), CLIMB_TOL, "m")
    out["STATUSTEXT during takeoff"] = said(c, t0 + REPLY_WINDOW)


async def land(c: Client, out: Observations) -> None:
    """NAV_LAND from the hover; what happens until the vehicle disarms itself."""
    start, t0 = c.mark(), time.monotonic()
    out["NAV_LAND"] = str(await c.command(mavlink2.MAV_CMD_NAV_LAND))
    got = await until_disarmed(c, 60.0)
    assert got is not None, "the vehicle did not disarm after landing"
    items = c.since(start)
    out["modes during landing"] = modes_seen(items)
    out["landed states during landing"] = landed_from(c, start)
    out["state when disarmed"] = state_text(got.msg)
    on_ground = next(
        (r.t for r in items if r.kind == "EXTENDED_SYS_STATE"
         and r.msg.landed_state == mavlink2.MAV_LANDED_STATE_ON_GROUND),
        None,
    )  # fmt: skip
    if on_ground is not None:
        out["NAV_LAND until ON_GROUND"] = Measured(
            round(on_ground - t0, 1), 0.0, "s", band=LANDING_BAND
        )
        out["ON_GROUND until disarmed (COM_DISARM_LAND 2 s)"] = Measured(
            round(got.t - on_ground, 2), 1.0, "s"
        )
    out["STATUSTEXT while landing"] = said(c, t0 + REPLY_WINDOW)


async def takeoff_and_land(c: Client) -> Observations:
    """Take off, what the hover refuses (modes that cannot run, disarming), land, and the
    auto-disarm after touchdown."""
    out: Observations = {}
    await take_off(c, out)
    for label, main, sub in (
        ("POSCTL", POSCTL, 0),
        ("AUTO.MISSION", AUTO, MISSION),
        ("OFFBOARD, no setpoints", OFFBOARD, 0),
    ):
        out[f"in the air, {label}"] = str(await c.set_mode(main, sub))
        out[f"in the air, {label}, then"] = await mode_after(c)
    out["in the air, disarm"] = str(await c.arm(False))
    out["in the air, NAV_TAKEOFF again"] = str(
        await c.command(mavlink2.MAV_CMD_NAV_TAKEOFF, NAN, 0, 0, NAN, NAN, NAN, NAN)
    )
    done = await c.heartbeat_where(lambda m: mode_name(m.custom_mode) == "AUTO.LOITER", 20.0)
    out["in the air, NAV_TAKEOFF again, then"] = None if done is None else state_text(done.msg)
    await land(c, out)
    return out


def switch_time(c: Client, t_last: float, left: Received) -> float:
    """When the vehicle left OFFBOARD, to a tenth of a second: between the last
    POSITION_TARGET_LOCAL_NED (10 Hz) with OFFBOARD's type_mask and the first with
    another, or the heartbeat (1 Hz) that showed the new mode if that came first."""
    targets = [r for r in c.received if r.kind == "POSITION_TARGET_LOCAL_NED" and r.t <= left.t]
    before = [r for r in targets if r.t <= t_last]
    if not before:
        return (t_last + left.t) / 2
    offboard_mask = before[-1].msg.type_mask
    lower, upper = t_last, left.t
    for r in targets[len(before) :]:
        if r.msg.type_mask != offboard_mask:
            upper = r.t
            break
        lower = r.t
    return (lower + upper) / 2


async def offboard_loss(c: Client, out: Observations, label: str) -> None:
    """Hover in OFFBOARD on a 20 Hz stream, stop it: the fallback, its delay, its texts."""
    async with c.streaming():
        await c.stream_setpoints(0.5)
        out[f"{label}: OFFBOARD with a stream"] = str(await c.set_mode(OFFBOARD))
        out[f"{label}: in OFFBOARD"] = await mode_after(c)
    t_last = time.monotonic()
    left = await c.heartbeat_where(lambda m: mode_name(m.custom_mode) != "OFFBOARD", 10.0)
    assert left is not None, "the vehicle stayed in OFFBOARD without setpoints"
    out[f"{label}: fallback"] = state_text(left.msg)
    delay = switch_time(c, t_last, left) - t_last
    out[f"{label}: left OFFBOARD after the last setpoint"] = Measured(round(delay, 2), 0.3, "s")
    down = await until_disarmed(c, 90.0)  # the fallback mode lands the vehicle
    assert down is not None, "the fallback did not land and disarm the vehicle"
    out[f"{label}: STATUSTEXT until disarmed"] = said(c, t_last, ALTITUDE_TEXT_TOL)
    out[f"{label}: state when disarmed"] = state_text(down.msg)


async def offboard(c: Client) -> Observations:
    """OFFBOARD in the air: entry with a setpoint stream, the fallback when the stream
    stops (COM_OF_LOSS_T, then COM_OBL_RC_ACT, no RC) and what it does until the vehicle
    is down and disarmed: the default (position mode, so Return without RC), then Land."""
    out: Observations = {}
    default = await c.param_value("COM_OBL_RC_ACT")
    await take_off(c, {})
    await offboard_loss(c, out, "COM_OBL_RC_ACT default")
    await c.set_mode(AUTO, LOITER)
    await c.param_set("COM_OBL_RC_ACT", 4, INT32)
    await take_off(c, {})
    await offboard_loss(c, out, "COM_OBL_RC_ACT 4")
    await c.param_set("COM_OBL_RC_ACT", default if default is not None else 0, INT32)
    return out


async def offboard_on_ground(c: Client) -> Observations:
    """MAVSDK's way into offboard: one setpoint, OFFBOARD, arm; then the stream stops
    while the vehicle is still on the ground."""
    out: Observations = {}
    await armable(c)
    c.setpoint()
    out["OFFBOARD after one setpoint"] = str(await c.set_mode(OFFBOARD))
    c.setpoint()  # MAVSDK's offboard plugin keeps streaming; this is its last one
    t_last = time.monotonic()
    out["arm at once"] = " + ".join((await c.arm()).acks)
    left = await c.heartbeat_where(lambda m: mode_name(m.custom_mode) != "OFFBOARD", 10.0)
    out["without setpoints, on the ground: fallback"] = (
        None if left is None else state_text(left.msg)
    )
    await asyncio.sleep(2.0)  # what the fallback mode says as it starts: an observation window
    out["STATUSTEXT from the arm on"] = said(c, t_last, ALTITUDE_TEXT_TOL)
    return out


SPURIOUS_CLIMB = 0.3  # m: a "Takeoff detected" with less climb than this was not one


async def preflight_disarm(c: Client) -> Observations:
    """Armed on the ground and left alone: PX4 disarms after COM_DISARM_PRFLT (10 s).
    PX4 on SIH now and then detects a takeoff that never happened (its estimate's vertical
    speed wandering at rest) and then disarms "by landing": that attempt is repeated."""
    for _ in range(2):
        out: Observations = {}
        await armable(c)
        ground_z = await local_z(c)
        start, t0 = c.mark(), time.monotonic()
        out["arm"] = str(await c.arm())
        got = await until_disarmed(c, 30.0)
        out["disarmed by itself after"] = (
            None if got is None else Measured(round(got.t - t0, 1), 1.5, "s")
        )
        out["STATUSTEXT"] = said(c, t0 + REPLY_WINDOW)
        zs = [r.msg.z for r in c.since(start) if r.kind == "LOCAL_POSITION_NED"]
        climbed = max((ground_z - z for z in zs), default=0.0)
        spurious = "Takeoff detected" in said(c, t0).texts and climbed < SPURIOUS_CLIMB
        if not spurious:
            break
        await rest(c)
    return out


@dataclass(frozen=True)
class Check:
    """One scripted check: its name, what it compares, and the function that runs it."""

    name: str
    run: Callable[[Client], Awaitable[Observations]]
    timeout: float = 120.0
    before_gcs: bool = False  # runs before the ground station's heartbeats start

    @property
    def about(self) -> str:
        doc = self.run.__doc__ or ""
        return " ".join(doc.split())


CHECKS: tuple[Check, ...] = (
    Check("prearm and GCS heartbeat", prearm_and_gcs, 90.0, before_gcs=True),
    Check("heartbeat", heartbeat),
    Check("parameter defaults", param_defaults),
    Check("PARAM_SET", param_set),
    Check("modes on the ground", modes_on_ground),
    Check("arming", arming),
    Check("commands", commands),
    Check("command targets", command_targets),
    Check("setpoint rules", setpoint_rules),
    Check("stream rates", stream_rates),
    Check("SET_MESSAGE_INTERVAL", message_interval),
    Check("REQUEST_MESSAGE", request_message),
    Check("takeoff and land", takeoff_and_land, 150.0),
    Check("offboard", offboard, 200.0),
    Check("offboard on the ground", offboard_on_ground),
    Check("auto-disarm", preflight_disarm),
)
