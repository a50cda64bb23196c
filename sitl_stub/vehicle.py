"""One vehicle's commander, as a pure state machine: messages and time in, replies out.

No sockets, no clocks, no numpy: the server feeds it decoded MAVLink messages with the
simulated time and a snapshot of the point mass (``Kin``), and calls ``update`` on a
fixed period. It answers with outgoing messages (``Out``), requests to the telemetry
scheduler (``SetInterval`` / ``SendNow``), and exposes ``guidance`` for the dynamics.

The rules imitate PX4's commander and navigator as a ground station sees them: arming
checks and refusals, mode switching, the offboard proof of life, failsafes (offboard
loss acts at once, GCS loss and battery after the COM_FAIL_ACT_T hold), auto-disarm,
and takeoff / land / RTL flown as PX4 flies them. Where this departs from
``PX4_FACTS.md``, ``docs/px4-behaviour.md`` says why.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from . import params as P
from . import setpoints
from .dynamics import GROUND_EPS, NAN, Guidance
from .modes import Main, Mode, from_custom
from .setpoints import NAN3, Vec3

# MAVLink constants used here (values from the common dialect).
MAV_TYPE_GCS = 6
RESULT_ACCEPTED = 0
RESULT_TEMPORARILY_REJECTED = 1
RESULT_DENIED = 2
RESULT_UNSUPPORTED = 3
RESULT_FAILED = 4
SEV_CRITICAL = 2
SEV_WARNING = 4
SEV_INFO = 6
FORCE_MAGIC = 21196
#: MAV_CMD_REQUEST_PROTOCOL_VERSION, MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
BROADCAST_COMMANDS = frozenset({519, 520})

CMD_NAV_RTL = 20
CMD_NAV_LAND = 21
CMD_NAV_TAKEOFF = 22
CMD_DO_SET_MODE = 176
CMD_ARM_DISARM = 400
CMD_GET_HOME_POSITION = 410
CMD_SET_MESSAGE_INTERVAL = 511
CMD_REQUEST_MESSAGE = 512
CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520

MSG_HOME_POSITION = 242
MSG_AUTOPILOT_VERSION = 148

LANDED_ON_GROUND = 1
LANDED_IN_AIR = 2
LANDED_TAKEOFF = 3
LANDED_LANDING = 4

BAT_OK, BAT_LOW, BAT_CRITICAL, BAT_EMERGENCY, BAT_FAILED = 0, 1, 2, 3, 4
BATTERY_ENDURANCE_S = 1200.0  # full to empty while armed
LAND_DETECT_S = 0.5  # ground contact this long = landed (PX4's land detector takes ~1 s)
TAKEOFF_ALT_RADIUS = 0.8  # NAV_MC_ALT_RAD: takeoff is done this close to the altitude
RTL_ARRIVE_RADIUS = 1.0


_SEVERITY = {Mode.POSCTL: 2, Mode.LOITER: 5, Mode.RTL: 6, Mode.LAND: 7}


def _severity(action: Mode | str) -> int:
    """PX4's failsafe Action order: the most severe active failsafe wins (disarm = 9)."""
    return _SEVERITY.get(action, 9) if isinstance(action, Mode) else 9


def _int(value: float, default: int = -1) -> int:
    """A command parameter as an int; NaN (MAVSDK's "unset") and garbage give ``default``."""
    return round(value) if math.isfinite(value) and abs(value) < 2**31 else default


@dataclass(frozen=True)
class Kin:
    """Snapshot of the point mass, local NED."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0
    yaw: float = 0.0

    @property
    def on_ground(self) -> bool:
        return self.z >= -GROUND_EPS


@dataclass(frozen=True)
class Out:
    """A message to send: pymavlink message name and fields."""

    name: str
    fields: dict[str, Any]


@dataclass(frozen=True)
class SetInterval:
    """Change a telemetry stream: interval in seconds, 0 = off, None = default."""

    msgid: int
    interval: float | None


@dataclass(frozen=True)
class SendNow:
    """Send one message now (MAV_CMD_REQUEST_MESSAGE)."""

    msgid: int


@dataclass(frozen=True)
class SetSigning:
    """Install (or, with an all-zero key, remove) the MAVLink 2 signing key."""

    key: bytes
    initial_timestamp: int


Action = Out | SetInterval | SendNow | SetSigning


@dataclass
class Failsafe:
    """An active failsafe: what caused it, when, and the action after the hold delay."""

    cause: str
    since: float
    action: Mode | str  # a Mode to switch to, or "disarm"
    delay: float  # hold before acting: COM_FAIL_ACT_T, or 0.0 (mode fallback, no second hold)
    acted: bool = False
    sticky: bool = False  # cleared only by a mode change or disarm once acted


@dataclass
class FlightLogEntry:
    """One line of the per-vehicle flight log in the report."""

    t: float
    event: str


@dataclass
class VehicleConfig:
    """Static facts about one vehicle."""

    sysid: int
    compid: int = 1
    streamable: frozenset[int] = frozenset()
    requestable: frozenset[int] = frozenset()
    origin_alt: float = 0.0  # AMSL altitude of the local origin (for NAV_TAKEOFF param7)


@dataclass
class Vehicle:
    """PX4's commander and navigator for one vehicle, without I/O."""

    cfg: VehicleConfig
    params: P.ParamStore = field(default_factory=P.ParamStore)
    mode: Mode = Mode.LOITER  # what HEARTBEAT reports (nav state)
    intent: Mode = Mode.LOITER  # what the user asked for (PX4's user intention)
    armed: bool = False
    guidance: Guidance = field(default_factory=Guidance)
    guidance_dirty: bool = True
    last_setpoint: float = -math.inf
    setpoint: setpoints.Setpoint | None = None
    setpoints_dropped: int = 0
    last_gcs: float = -math.inf
    last_manual: float = -math.inf
    manual: tuple[float, float, float, float] = (0.0, 0.0, 500.0, 0.0)
    arm_time: float = 0.0
    left_ground: bool = False
    ground_since: float | None = None
    home: tuple[float, float, float] = (0.0, 0.0, 0.0)
    failsafe: Failsafe | None = None
    battery: float = 1.0
    battery_failed: bool = False
    battery_warning: int = BAT_OK
    rtl_phase: str = ""
    hold_target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    takeoff_z: float = NAN  # local z commanded by NAV_TAKEOFF param7, NaN = MIS_TAKEOFF_ALT
    rtl_since: float = 0.0
    log: list[FlightLogEntry] = field(default_factory=list)
    kin: Kin = field(default_factory=Kin)
    now: float = 0.0

    def __post_init__(self) -> None:
        self.params.set("MAV_SYS_ID", self.cfg.sysid)
        self._log(0.0, f"boot {self.mode.label}")

    # ------------------------------------------------------------------ helpers
    def _log(self, t: float, event: str) -> None:
        self.log.append(FlightLogEntry(round(t, 3), event))

    def record(self, t: float, event: str) -> None:
        """Add an outside event (a fault) to the flight log."""
        self._log(t, event)

    def _text(self, severity: int, text: str) -> Out:
        return Out("STATUSTEXT", {"severity": severity, "text": text[:50]})

    def _ack(self, command: int, result: int, src: tuple[int, int]) -> Out:
        return Out(
            "COMMAND_ACK",
            {
                "command": command,
                "result": result,
                "progress": 0,
                "result_param2": 0,
                "target_system": src[0],
                "target_component": src[1],
            },
        )

    def offboard_signal(self, now: float) -> bool:
        """PX4 offboardCheck: a valid setpoint arrived within COM_OF_LOSS_T."""
        return now - self.last_setpoint <= self.params["COM_OF_LOSS_T"]

    def manual_signal(self, now: float) -> bool:
        """A MANUAL_CONTROL stream (RC or joystick) within COM_RC_LOSS_T."""
        return now - self.last_manual <= self.params["COM_RC_LOSS_T"]

    def gcs_connected(self, now: float) -> bool:
        """A GCS heartbeat within COM_DL_LOSS_T."""
        return now - self.last_gcs <= self.params["COM_DL_LOSS_T"]

    @property
    def in_air(self) -> bool:
        return self.armed and self.left_ground and self.ground_since is None

    @property
    def landed_state(self) -> int:
        """EXTENDED_SYS_STATE.landed_state."""
        if not self.in_air:
            return LANDED_ON_GROUND
        if self.mode == Mode.TAKEOFF:
            return LANDED_TAKEOFF
        if self.mode == Mode.LAND or (self.mode == Mode.RTL and self.rtl_phase == "land"):
            return LANDED_LANDING
        return LANDED_IN_AIR

    @property
    def system_status(self) -> int:
        """MAV_STATE: STANDBY disarmed, ACTIVE armed, CRITICAL in an acted failsafe."""
        if self.failsafe is not None and self.armed:
            return 5
        return 4 if self.armed else 3

    def health_ok(self) -> bool:
        """Preflight health: what SYS_STATUS's PREARM_CHECK bit reports."""
        return not self.battery_failed and self.battery_warning < BAT_EMERGENCY

    # ------------------------------------------------------------- mode checks
    def _mode_can_run(self, mode: Mode, now: float) -> str | None:
        """None if PX4 would allow entering ``mode`` now, else the reason."""
        main = mode.value[0]
        if main in (Main.POSCTL, Main.ALTCTL, Main.STABILIZED, Main.MANUAL):
            if not self.manual_signal(now):
                return "No manual control input"
            if main != Main.POSCTL:
                return None
        if mode == Mode.MISSION:
            return "No valid mission available"
        if mode == Mode.OFFBOARD and self.armed and not self.offboard_signal(now):
            return "No offboard signal"
        return None

    def arming_refusal(self, now: float) -> str | None:
        """Why PX4 would refuse to arm now (None = armable): health, GCS link, mode."""
        if not self.health_ok():
            return "Arming denied: battery unhealthy"
        if self.params["NAV_DLL_ACT"] > 0 and not self.gcs_connected(now):
            return "Arming denied: No connection to the GCS"
        if self.mode in (Mode.LAND, Mode.RTL):
            return f"Arming denied: not possible in {self.mode.label}"
        if self.mode == Mode.OFFBOARD and not self.offboard_signal(now):
            return "Arming denied: No offboard signal"
        return self._mode_can_run(self.mode, now)

    # ------------------------------------------------------------- transitions
    def _set_mode(
        self,
        mode: Mode,
        now: float,
        *,
        intent: bool = True,
        target: tuple[float, float, float] | None = None,
    ) -> None:
        if intent:
            self.intent = mode
            self.failsafe = None
        if mode == self.mode:
            return
        self.mode = mode
        self._log(now, mode.label)
        self._enter(mode, target)

    def _enter(self, mode: Mode, target: tuple[float, float, float] | None = None) -> None:
        """Navigator setup on entering a mode: where to hold, climb to, or return from."""
        k = self.kin
        hz = self.home[2]
        self.rtl_phase = ""
        if target is not None:
            self.hold_target = target
        elif mode in (Mode.LOITER, Mode.POSCTL):
            self.hold_target = (k.x, k.y, k.z if self.in_air else 0.0)
        elif mode == Mode.TAKEOFF:
            z = self.takeoff_z
            if not math.isfinite(z):
                z = hz - self.params["MIS_TAKEOFF_ALT"]
            self.hold_target = (k.x, k.y, z)
        elif mode == Mode.LAND:
            self.hold_target = (k.x, k.y, 0.0)
        elif mode == Mode.RTL:
            self.rtl_phase = "climb"
            self.hold_target = (k.x, k.y, min(k.z, hz - self.params["RTL_RETURN_ALT"]))
        self._guide()

    def arm(self, now: float) -> None:
        self.armed = True
        self.arm_time = now
        self.left_ground = False
        self.ground_since = None
        self.home = (self.kin.x, self.kin.y, self.kin.z)  # PX4 sets home on arming
        self._log(now, "armed")
        self._enter(self.mode)

    def disarm(self, now: float, why: str) -> None:
        self.armed = False
        self.failsafe = None
        self._log(now, f"disarmed ({why})")
        self._guide()

    # ---------------------------------------------------------------- guidance
    def _g(
        self,
        pos: Vec3,
        vel: Vec3 = NAN3,
        acc: Vec3 = NAN3,
        yaw: float = NAN,
        yaw_rate: float = NAN,
        max_xy: float | None = None,
        max_up: float | None = None,
    ) -> Guidance:
        """Guidance with the vehicle's MPC_* speed and acceleration limits (speed
        optionally tighter)."""
        return Guidance(
            pos,
            vel,
            acc,
            yaw,
            yaw_rate,
            self.params["MPC_XY_VEL_MAX"] if max_xy is None else max_xy,
            self.params["MPC_Z_VEL_MAX_UP"] if max_up is None else max_up,
            self.params["MPC_Z_VEL_MAX_DN"],
            self.params["MPC_ACC_HOR_MAX"],
            self.params["MPC_ACC_UP_MAX"],
            self.params["MPC_ACC_DOWN_MAX"],
        )

    def _land_speed(self) -> float:
        alt = -self.kin.z
        slow, fast = self.params["MPC_LAND_SPEED"], self.params["MPC_Z_VEL_MAX_DN"]
        alt2 = self.params["MPC_LAND_ALT2"]
        if alt <= alt2:
            return slow
        return min(fast, slow + (fast - slow) * (alt - alt2) / alt2)

    def _guide(self) -> None:
        """Recompute the guidance for the current mode and state."""
        hx, hy, hz = self.hold_target
        if not self.armed:
            g = Guidance()
        elif self.mode == Mode.OFFBOARD and self.setpoint is not None:
            sp = self.setpoint
            g = self._g(sp.pos, sp.vel, sp.acc, sp.yaw, sp.yaw_rate)
        elif self.mode == Mode.TAKEOFF:
            g = self._g((hx, hy, hz), max_up=self.params["MPC_TKO_SPEED"])
        elif self.mode == Mode.LAND:
            g = self._g((hx, hy, NAN), (NAN, NAN, self._land_speed()))
        elif self.mode == Mode.RTL:
            g = self._rtl_guidance()
        elif self.mode == Mode.POSCTL:
            g = self._posctl_guidance()
        elif not self.in_air and self.mode == Mode.LOITER:
            g = Guidance()  # on the ground in hold: stay put
        else:
            g = self._g((hx, hy, hz))
        if g != self.guidance:
            self.guidance = g
            self.guidance_dirty = True

    def _rtl_guidance(self) -> Guidance:
        hx, hy, hz = self.home
        cruise = self.params["MPC_XY_CRUISE"]
        if self.rtl_phase == "climb":
            return self._g(self.hold_target)
        if self.rtl_phase == "return":
            return self._g((hx, hy, self.hold_target[2]), max_xy=cruise)
        if self.rtl_phase == "descend":
            z = max(self.hold_target[2], hz - self.params["RTL_DESCEND_ALT"])
            return self._g((hx, hy, z))
        return self._g((hx, hy, NAN), (NAN, NAN, self._land_speed()))

    def _posctl_guidance(self) -> Guidance:
        """Sticks → velocity (PX4 position mode, simplified: x/y/z/r in ±1000, z 0..1000)."""
        x, y, z, r = self.manual
        vmax = self.params["MPC_XY_VEL_MAX"]
        c, s = math.cos(self.kin.yaw), math.sin(self.kin.yaw)
        fwd, right = x / 1000.0 * vmax, y / 1000.0 * vmax
        vz = -(z - 500.0) / 500.0 * self.params["MPC_Z_VEL_MAX_UP"]
        vel = (c * fwd - s * right, s * fwd + c * right, vz)
        return self._g(NAN3, vel, yaw_rate=r / 1000.0)

    # ---------------------------------------------------------------- messages
    def handle(self, msg: Any, src: tuple[int, int], now: float, kin: Kin) -> list[Action]:
        """React to one message from (src_sys, src_comp)."""
        self.now, self.kin = now, kin
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            if msg.type == MAV_TYPE_GCS:
                self.last_gcs = now
            return []
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._on_setpoint(msg, now)
            return []
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            return self._on_command(msg, src, now)
        if kind == "SET_MODE":
            if msg.target_system == self.cfg.sysid:
                self._do_set_mode(
                    msg.base_mode,
                    (msg.custom_mode >> 16) & 0xFF,
                    (msg.custom_mode >> 24) & 0xFF,
                    now,
                )
            return []
        if kind == "MANUAL_CONTROL":
            if msg.target in (0, self.cfg.sysid):
                self.last_manual = now
                self.manual = (msg.x, msg.y, msg.z, msg.r)
                if self.mode == Mode.POSCTL:
                    self._guide()
            return []
        if kind.startswith("PARAM_"):
            return self._on_param(msg, now)
        if kind == "SETUP_SIGNING":
            return self._on_setup_signing(msg)
        if kind == "TIMESYNC" and msg.tc1 == 0:
            return [
                Out(
                    "TIMESYNC",
                    {
                        "tc1": int(now * 1e9),
                        "ts1": msg.ts1,
                        "target_system": src[0],
                        "target_component": src[1],
                    },
                )
            ]
        return []

    def _on_setup_signing(self, msg: Any) -> list[Action]:
        if msg.target_system != self.cfg.sysid:
            return []
        if self.armed:
            return [self._text(SEV_CRITICAL, "Signing key not changed: vehicle armed")]
        key = bytes(msg.secret_key)
        self._log(self.now, "signing off" if not any(key) else "signing key installed")
        return [SetSigning(key, int(msg.initial_timestamp))]

    def _on_setpoint(self, msg: Any, now: float) -> None:
        result = setpoints.parse(msg, self.cfg.sysid, self.cfg.compid, self.kin.yaw)
        if isinstance(result, setpoints.Dropped):
            self.setpoints_dropped += 1
            return
        self.last_setpoint = now
        self.setpoint = result
        if self.failsafe is not None and self.failsafe.cause == "offboard":
            self._clear_failsafe(now)
        if self.mode == Mode.OFFBOARD:
            self._guide()

    def _target_ok(self, msg: Any) -> bool:
        """mavlink_receiver.cpp evaluate_target_ok: a command must name this system
        (component: ours or 0 = all); only the two capability requests may be broadcast
        (target_system 0, any component)."""
        if msg.command in BROADCAST_COMMANDS:
            return msg.target_system in (0, self.cfg.sysid)
        return msg.target_system == self.cfg.sysid and msg.target_component in (0, self.cfg.compid)

    def _on_command(self, msg: Any, src: tuple[int, int], now: float) -> list[Action]:
        cmd = msg.command
        if not self._target_ok(msg):
            return [self._ack(cmd, RESULT_FAILED, src)]
        p = (msg.param1, msg.param2, msg.param3, msg.param4)
        p7 = msg.z if msg.get_type() == "COMMAND_INT" else msg.param7
        out: list[Action] = []
        if cmd == CMD_ARM_DISARM:
            result = self._cmd_arm(p[0], p[1], now, out)
        elif cmd == CMD_DO_SET_MODE:
            result = self._do_set_mode(_int(p[0]), _int(p[1]), _int(p[2]), now, out)
        elif cmd == CMD_NAV_TAKEOFF:
            result = self._cmd_takeoff(p7, now, out)
        elif cmd == CMD_NAV_LAND:
            result = self._switch(Mode.LAND, now, out, "Landing at current position")
        elif cmd == CMD_NAV_RTL:
            result = self._switch(Mode.RTL, now, out, "Returning to launch")
        elif cmd == CMD_SET_MESSAGE_INTERVAL:
            result = self._cmd_interval(_int(p[0]), p[1], out)
        elif cmd in (
            CMD_REQUEST_MESSAGE,
            CMD_GET_HOME_POSITION,
            CMD_REQUEST_AUTOPILOT_CAPABILITIES,
        ):
            msgid = {
                CMD_GET_HOME_POSITION: MSG_HOME_POSITION,
                CMD_REQUEST_AUTOPILOT_CAPABILITIES: MSG_AUTOPILOT_VERSION,
            }.get(cmd, _int(p[0]))
            if msgid in self.cfg.requestable:
                result = RESULT_ACCEPTED
                out.append(SendNow(msgid))
            else:
                result = RESULT_UNSUPPORTED
        else:
            result = RESULT_UNSUPPORTED
        return [self._ack(cmd, result, src), *out]

    def _cmd_arm(self, p1: float, p2: float, now: float, out: list[Action]) -> int:
        forced = _int(p2) == FORCE_MAGIC
        if p1 >= 0.5:
            if self.armed:
                return RESULT_ACCEPTED
            refusal = None if forced else self.arming_refusal(now)
            if refusal:
                out.append(self._text(SEV_CRITICAL, refusal))
                return RESULT_TEMPORARILY_REJECTED
            self.arm(now)
            return RESULT_ACCEPTED
        if not self.armed:
            return RESULT_ACCEPTED
        if self.in_air and not forced:
            out.append(self._text(SEV_CRITICAL, "Disarming denied: not landed"))
            return RESULT_TEMPORARILY_REJECTED
        self.disarm(now, "forced" if forced else "command")
        return RESULT_ACCEPTED

    def _do_set_mode(
        self, base: int, main: int, sub: int, now: float, out: list[Action] | None = None
    ) -> int:
        out = out if out is not None else []
        mode = from_custom(main, sub) if base & 1 else None
        if mode is None:
            out.append(self._text(SEV_CRITICAL, f"Mode {main}.{sub} not supported"))
            return RESULT_TEMPORARILY_REJECTED
        return self._switch(mode, now, out, None)

    def _switch(self, mode: Mode, now: float, out: list[Action], info: str | None) -> int:
        reason = self._mode_can_run(mode, now)
        if reason:
            out.append(
                self._text(
                    SEV_CRITICAL, f"Switching to {mode.label} is not possible: {reason}"[:50]
                )
            )
            return RESULT_TEMPORARILY_REJECTED
        if info:
            out.append(self._text(SEV_INFO, info))
        self._set_mode(mode, now)
        return RESULT_ACCEPTED

    def _cmd_takeoff(self, p7: float, now: float, out: list[Action]) -> int:
        if self.in_air and self.mode != Mode.TAKEOFF:
            out.append(self._text(SEV_CRITICAL, "Takeoff denied! Please disarm and retry"))
            return RESULT_TEMPORARILY_REJECTED
        # param7 is an AMSL altitude (NaN: MIS_TAKEOFF_ALT above home).
        self.takeoff_z = self.cfg.origin_alt - p7 if math.isfinite(p7) else NAN
        if self.mode == Mode.TAKEOFF:
            self._enter(Mode.TAKEOFF)
            return RESULT_ACCEPTED
        return self._switch(Mode.TAKEOFF, now, out, None)

    def _cmd_interval(self, msgid: int, interval_us: float, out: list[Action]) -> int:
        if msgid not in self.cfg.streamable or not math.isfinite(interval_us):
            return RESULT_UNSUPPORTED
        if interval_us == 0:
            out.append(SetInterval(msgid, None))
        elif interval_us < 0:
            out.append(SetInterval(msgid, 0.0))
        else:
            out.append(SetInterval(msgid, interval_us * 1e-6))
        return RESULT_ACCEPTED

    def _on_param(self, msg: Any, now: float) -> list[Action]:
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            if msg.target_system not in (0, self.cfg.sysid):
                return []
            return [self._param_value(i) for i in range(len(self.params))]
        if msg.target_system != self.cfg.sysid or msg.target_component not in (0, self.cfg.compid):
            return []
        if kind == "PARAM_REQUEST_READ":
            idx = msg.param_index if msg.param_index >= 0 else self.params.index(msg.param_id)
            if idx is None or not 0 <= idx < len(self.params):
                return [self._text(SEV_WARNING, f"unknown param: {msg.param_id}")]
            return [self._param_value(idx)]
        if kind == "PARAM_SET":
            idx = self.params.index(msg.param_id)
            if idx is None:
                return [self._text(SEV_WARNING, f"unknown param: {msg.param_id}")]
            spec = P.SPECS[idx]
            value = P.decode(spec, msg.param_value)
            if math.isfinite(value):
                self.params.set(spec.name, value)
                self._log(now, f"param {spec.name}={value:g}")
                self._guide()
            return [self._param_value(idx)]
        return []

    def _param_value(self, idx: int) -> Out:
        spec = P.SPECS[idx]
        return Out(
            "PARAM_VALUE",
            {
                "param_id": spec.name.encode(),
                "param_value": P.encode(spec, self.params.values[idx]),
                "param_type": spec.type,
                "param_count": len(self.params),
                "param_index": idx,
            },
        )

    # ------------------------------------------------------------------ update
    def update(self, now: float, kin: Kin, dt: float) -> list[Action]:
        """Timers and state that move with time: land detector, modes, failsafes, battery."""
        self.now, self.kin = now, kin
        out: list[Action] = []
        self._battery(now, dt, out)
        if self.armed:
            self._land_detector(now, out)
        if self.armed:
            self._navigate(now, out)
            self._failsafes(now, out)
        self._guide()
        return out

    def _land_detector(self, now: float, out: list[Action]) -> None:
        k = self.kin
        if not k.on_ground:
            self.left_ground = True
            self.ground_since = None
        elif self.left_ground and self.ground_since is None and k.vz >= -0.05:
            self.ground_since = now
        if not self.left_ground:
            if now - self.arm_time > self.params["COM_DISARM_PRFLT"] > 0:
                out.append(self._text(SEV_INFO, "Disarmed by auto preflight disarming"))
                self.disarm(now, "auto preflight disarming")
            return
        landed_for = -1.0 if self.ground_since is None else now - self.ground_since - LAND_DETECT_S
        if landed_for >= self.params["COM_DISARM_LAND"] >= 0:
            out.append(self._text(SEV_INFO, "Disarmed by landing"))
            self.disarm(now, "landing")

    def _navigate(self, now: float, out: list[Action]) -> None:
        k = self.kin
        if self.mode == Mode.TAKEOFF:
            if self.left_ground and abs(k.z - self.hold_target[2]) <= TAKEOFF_ALT_RADIUS:
                self.takeoff_z = NAN
                self._set_mode(Mode.LOITER, now, target=self.hold_target)
        elif self.mode == Mode.RTL:
            self._rtl_progress(now)

    def _rtl_progress(self, now: float) -> None:
        k, (hx, hy, hz) = self.kin, self.home
        if self.rtl_phase == "climb":
            if abs(k.z - self.hold_target[2]) < 0.5:
                self.rtl_phase = "return"
        elif self.rtl_phase == "return":
            if math.hypot(k.x - hx, k.y - hy) < RTL_ARRIVE_RADIUS:
                self.rtl_phase = "descend"
                self.rtl_since = now
        elif self.rtl_phase == "descend":
            target = max(self.hold_target[2], hz - self.params["RTL_DESCEND_ALT"])
            if k.z >= target - 0.5 and now - self.rtl_since >= self.params["RTL_LAND_DELAY"]:
                self.rtl_phase = "land"

    def _failsafes(self, now: float, out: list[Action]) -> None:
        lost = self.intent == Mode.OFFBOARD and not self.offboard_signal(now)
        if lost and self.failsafe is None:
            # PX4's mode fallback (failsafe.cpp checkModeFallback): a pilot may always
            # take over, so COM_FAIL_ACT_T's hold does not apply: COM_OBL_RC_ACT at once.
            fallback = self._offboard_loss_action(now)
            self._start_failsafe(now, "offboard", fallback, out, delayed=False)
        gcs_act = int(self.params["NAV_DLL_ACT"])
        gcs_lost = gcs_act > 0 and self.in_air and not self.gcs_connected(now)
        if gcs_lost and (self.failsafe is None or self.failsafe.cause != "gcs"):
            action: Mode | str = {1: Mode.LOITER, 2: Mode.RTL, 3: Mode.LAND}.get(gcs_act, "disarm")
            self._start_failsafe(now, "gcs", action, out, sticky=True)
        fs = self.failsafe
        if fs is not None and not fs.acted and now - fs.since >= fs.delay:
            fs.acted = True
            if fs.action == "disarm":
                self.disarm(now, f"failsafe {fs.cause}")
            elif isinstance(fs.action, Mode):
                out.append(self._text(SEV_WARNING, f"Failsafe activated: {fs.action.label}"))
                self._set_mode(fs.action, now, intent=False)

    def _offboard_loss_action(self, now: float) -> Mode | str:
        act = int(self.params["COM_OBL_RC_ACT"])
        if act in (0, 1, 2):  # position/altitude/stabilized fall back to Hold without RC
            return Mode.POSCTL if self.manual_signal(now) else Mode.LOITER
        return {3: Mode.RTL, 4: Mode.LAND, 5: Mode.LOITER}.get(act, "disarm")

    def _start_failsafe(
        self,
        now: float,
        cause: str,
        action: Mode | str,
        out: list[Action],
        sticky: bool = False,
        delayed: bool = True,
    ) -> None:
        """Enter a failsafe, replacing an active one only if ``action`` is more severe.

        ``delayed`` (PX4's UserTakeoverAllowed::Auto: GCS loss, battery): Hold now and
        the action after COM_FAIL_ACT_T, so a pilot can take over first; at once if a
        failsafe had already acted, as PX4 does not hold twice. Not ``delayed`` (a mode
        fallback: offboard loss): the action in this very step."""
        old = self.failsafe
        if old is not None and _severity(action) <= _severity(old.action):
            return
        hold = delayed and not (old is not None and old.acted)
        delay = self.params["COM_FAIL_ACT_T"] if hold else 0.0
        self.failsafe = Failsafe(cause, now, action, delay, sticky=sticky)
        text = {
            "offboard": "No offboard signal",
            "gcs": "No connection to the GCS",
            "battery": "Battery level",
        }[cause]
        holding = ", holding" if hold else ""
        out.append(self._text(SEV_CRITICAL, f"Failsafe: {text}{holding}"))
        self._log(now, f"failsafe {cause}")
        if hold:
            self._set_mode(Mode.LOITER if self.in_air else self.mode, now, intent=False)

    def _clear_failsafe(self, now: float) -> None:
        fs = self.failsafe
        if fs is None or (fs.sticky and fs.acted):
            return
        self.failsafe = None
        self._log(now, f"failsafe {fs.cause} cleared")
        self._set_mode(self.intent, now, intent=False)

    def _battery(self, now: float, dt: float, out: list[Action]) -> None:
        if self.armed and not self.battery_failed:
            self.battery = max(0.0, self.battery - dt / BATTERY_ENDURANCE_S)
        level = self.battery_level()
        if level > self.battery_warning:
            self.battery_warning = level
            names = {
                BAT_LOW: "Low battery level",
                BAT_CRITICAL: "Critical battery level",
                BAT_EMERGENCY: "Emergency battery level",
                BAT_FAILED: "Battery failure",
            }
            out.append(self._text(SEV_CRITICAL, names[level]))
            self._log(now, names[level].lower())
            self._battery_action(now, level, out)

    def battery_level(self) -> int:
        """BATTERY_STATUS.charge_state-like warning level from the remaining charge."""
        if self.battery_failed:
            return BAT_FAILED
        if self.battery <= self.params["BAT_EMERGEN_THR"]:
            return BAT_EMERGENCY
        if self.battery <= self.params["BAT_CRIT_THR"]:
            return BAT_CRITICAL
        if self.battery <= self.params["BAT_LOW_THR"]:
            return BAT_LOW
        return BAT_OK

    def _battery_action(self, now: float, level: int, out: list[Action]) -> None:
        act = int(self.params["COM_LOW_BAT_ACT"])
        if not self.in_air or act == 0 or level < BAT_CRITICAL:
            return
        target = Mode.LAND if act == 2 or level >= BAT_EMERGENCY else Mode.RTL
        self._start_failsafe(now, "battery", target, out, sticky=True)

    def fail_battery(self, now: float) -> None:
        """Fault injection: the battery reports failure and collapses to empty."""
        self.battery_failed = True
        self.battery = 0.0
