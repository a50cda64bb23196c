"""PX4's commander for one vehicle, without I/O: arming, modes, failsafes, auto-disarm.

A pure state machine in the spirit of ``src/modules/commander/Commander.cpp``: it holds
the mode the vehicle flies (PX4's nav state) apart from the mode the user asked for
(PX4's user intention), refuses arming and mode switches PX4 would refuse, runs the
failsafes, and keeps the guidance the dynamics track. Time comes in as arguments;
messages for the ground station come out as ``actions``.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

from . import guidance
from .actions import Action, status_text
from .battery import WARNING_TEXT, Battery, BatteryWarning
from .dynamics import Guidance, Kin, Vec3
from .failsafe import (
    DISARM,
    Failsafe,
    FailsafeAction,
    Failsafes,
    battery_action,
    gcs_loss_action,
    offboard_loss_action,
)
from .flight_log import FlightLog
from .inputs import Inputs
from .land_detector import LANDING, TAKEOFF, LandDetector
from .modes import Main, Mode
from .navigator import Navigator
from .params import ParamStore

_MANUAL_MAINS = (Main.POSCTL, Main.ALTCTL, Main.STABILIZED, Main.MANUAL, Main.ACRO)
#: modes PX4 does not return to after a disarm: those that prevent arming, and takeoff
#: (``UserModeIntention``: ``_nav_state_after_disarming``)
_NOT_AFTER_DISARM = (Mode.LAND, Mode.RTL, Mode.TAKEOFF)
INFO = mavlink2.MAV_SEVERITY_INFO


class Commander:
    """Arming and mode state machine of one vehicle, with the parts it consults."""

    def __init__(self, params: ParamStore, log: FlightLog) -> None:
        self.params = params
        self.log = log
        self.inputs = Inputs(params)
        self.battery = Battery(params)
        self.land = LandDetector(params)
        self.navigator = Navigator(params)
        self.failsafes = Failsafes()
        self.mode = Mode.LOITER  # what HEARTBEAT reports (nav state)
        self.intent = Mode.LOITER  # what the user asked for (PX4's user intention)
        self.after_disarm = Mode.LOITER  # the mode a disarm returns to
        self.armed = False
        self.home: Vec3 = (0.0, 0.0, 0.0)
        self.guidance = Guidance()
        self.guidance_dirty = True
        self.kin = Kin()
        self.now = 0.0

    def observe(self, now: float, kin: Kin) -> None:
        """The simulated time and the point mass as of the next message or update."""
        self.now, self.kin = now, kin

    # ---------------------------------------------------------------- status
    @property
    def failsafe(self) -> Failsafe | None:
        return self.failsafes.active

    @property
    def in_air(self) -> bool:
        return self.armed and self.land.airborne

    @property
    def landed_state(self) -> int:
        """EXTENDED_SYS_STATE.landed_state."""
        if not self.in_air:
            return int(mavlink2.MAV_LANDED_STATE_ON_GROUND)
        if self.mode == Mode.TAKEOFF:
            return int(mavlink2.MAV_LANDED_STATE_TAKEOFF)
        if self.mode == Mode.LAND or (self.mode == Mode.RTL and self.navigator.landing):
            return int(mavlink2.MAV_LANDED_STATE_LANDING)
        return int(mavlink2.MAV_LANDED_STATE_IN_AIR)

    @property
    def system_status(self) -> int:
        """MAV_STATE as PX4's HEARTBEAT has it: disarmed, STANDBY if it could arm now and
        UNINIT if not (PX4's arming state stays "init"); armed, ACTIVE, or CRITICAL in a
        failsafe."""
        if not self.armed:
            if self.arming_refusal(self.now) is None:
                return int(mavlink2.MAV_STATE_STANDBY)
            return int(mavlink2.MAV_STATE_UNINIT)
        if self.failsafe is not None:
            return int(mavlink2.MAV_STATE_CRITICAL)
        return int(mavlink2.MAV_STATE_ACTIVE)

    def health_ok(self) -> bool:
        """Preflight health: what SYS_STATUS's PREARM_CHECK bit reports."""
        return self.battery.healthy

    # ---------------------------------------------------------------- checks
    def mode_can_run(self, mode: Mode, now: float) -> str | None:
        """None if PX4 would allow entering ``mode`` now, else the reason."""
        main = mode.value[0]
        if main in _MANUAL_MAINS:
            if not self.inputs.manual_signal(now):
                return "No manual control input"
            if main != Main.POSCTL:
                return None
        if mode == Mode.MISSION:
            return "No valid mission available"
        if mode == Mode.OFFBOARD and self.armed and not self.inputs.offboard_signal(now):
            return "No offboard signal"
        return None

    def arming_refusal(self, now: float) -> str | None:
        """Why PX4 would refuse to arm now (None = armable): battery, GCS link, mode.

        The one home of every arming refusal: SYS_STATUS's PREARM_CHECK bit is healthy
        exactly when this is None, as PX4 derives both from the same checks
        (``src/modules/commander/HealthAndArmingChecks/``), so a client that sees
        "armable" and arms at once is not refused."""
        battery = self.battery.level()
        if not self.health_ok() or battery == BatteryWarning.FAILED:
            return "Arming denied: battery unhealthy"
        if battery >= BatteryWarning.CRITICAL:  # batteryCheck.cpp: critical or worse
            return "Arming denied: Low battery"
        # rcAndDataLinkCheck.cpp: a GCS heartbeat on any link within COM_DL_LOSS_T; the
        # commander starts with the connection lost, so not before the first one.
        if self.params["NAV_DLL_ACT"] > 0 and not self.inputs.gcs_connected(now):
            return "Arming denied: No connection to the GCS"
        if self.mode in (Mode.LAND, Mode.RTL):
            return f"Arming denied: not possible in {self.mode.label}"
        if self.mode == Mode.OFFBOARD and not self.inputs.offboard_signal(now):
            return "Arming denied: No offboard signal"
        reason = self.mode_can_run(self.mode, now)
        return None if reason is None else f"Arming denied: {reason}"

    # ----------------------------------------------------------- transitions
    def set_mode(
        self,
        mode: Mode,
        now: float,
        *,
        intent: bool = True,
        target: Vec3 | None = None,
        out: list[Action] | None = None,
    ) -> None:
        """Fly ``mode``; as the user's intention (``intent``) this also ends a failsafe.
        What PX4 says on entering it (a return's altitude) goes to ``out``."""
        if intent:
            self.intent = mode
            self.failsafes.active = None
            if mode not in _NOT_AFTER_DISARM:
                self.after_disarm = mode
        if mode == self.mode:
            return
        self.mode = mode
        self.log.add(now, mode.label)
        self._enter(mode, target, out)

    def reenter_mode(self, out: list[Action]) -> None:
        """Set the current mode up again (a new takeoff altitude in TAKEOFF)."""
        self._enter(self.mode, out=out)

    def _enter(
        self, mode: Mode, target: Vec3 | None = None, out: list[Action] | None = None
    ) -> None:
        said = out if self.armed else None  # PX4's navigator speaks only while armed
        self.navigator.enter(mode, self.kin, self.home, self.in_air, target, said)
        if mode == Mode.TAKEOFF:
            spooled_up = self.land.arm_time + self.params["COM_SPOOLUP_TIME"]
            self.navigator.start_takeoff(self.now, spooled_up, self.in_air)
            if said is not None:
                self.navigator.announce_takeoff(said)
        self.guide()

    def arm(self, now: float, out: list[Action]) -> None:
        self.armed = True
        self.land.reset(now)
        self.home = (self.kin.x, self.kin.y, self.kin.z)  # PX4 sets home on arming
        self.log.add(now, "armed")
        out.append(status_text(INFO, "Armed by external command"))
        self._enter(self.mode, out=out)

    def disarm(self, now: float, why: str, out: list[Action]) -> None:
        """Disarm (``why``: PX4's reason, "external command", "landing", ...) and go back
        to the last mode the user chose that allows arming, as PX4 does."""
        self.armed = False
        self.failsafes.active = None
        self.log.add(now, f"disarmed ({why})")
        out.append(status_text(INFO, f"Disarmed by {why}"))
        self.set_mode(self.after_disarm, now)
        self.guide()

    def offboard_setpoint(self, now: float) -> None:
        """A valid setpoint arrived: it ends an offboard-loss failsafe, and steers OFFBOARD."""
        active = self.failsafe
        if active is not None and active.cause == "offboard":
            self._clear_failsafe(now)
        if self.mode == Mode.OFFBOARD:
            self.guide()

    def guide(self) -> None:
        """Recompute the guidance for the current mode and state."""
        setpoint = self.inputs.setpoint
        if not self.armed:
            new = Guidance()
        elif self.mode == Mode.OFFBOARD and setpoint is not None:
            new = guidance.offboard(self.params, setpoint)
        elif self.mode == Mode.POSCTL:
            new = guidance.position_mode(self.params, self.inputs.sticks, self.kin.yaw)
        else:
            new = self.navigator.guidance(self.mode, self.kin, self.home, self.in_air, self.now)
        if new != self.guidance:
            self.guidance = new
            self.guidance_dirty = True

    # ---------------------------------------------------------------- update
    def update(self, now: float, kin: Kin, dt: float) -> list[Action]:
        """Timers and state that move with time: battery, land detector, modes, failsafes."""
        self.observe(now, kin)
        out: list[Action] = []
        self._battery_step(now, dt, out)
        if self.armed:
            self._land_detector_step(now, out)
        if self.armed:
            self._navigate(now, out)
            self._failsafes_step(now, out)
        self.guide()
        return out

    def _battery_step(self, now: float, dt: float, out: list[Action]) -> None:
        self.battery.drain(dt, self.armed)
        level = self.battery.new_warning()
        if level is None:
            return
        out.append(status_text(mavlink2.MAV_SEVERITY_CRITICAL, WARNING_TEXT[level]))
        self.log.add(now, WARNING_TEXT[level].lower())
        action = battery_action(int(self.params["COM_LOW_BAT_ACT"]), level)
        if self.in_air and action is not None:
            self._start_failsafe(now, "battery", action, out, sticky=True)

    def _land_detector_step(self, now: float, out: list[Action]) -> None:
        event = self.land.update(now, self.kin)
        if event == TAKEOFF:
            out.append(status_text(INFO, "Takeoff detected"))
        elif event == LANDING:
            out.append(status_text(INFO, "Landing detected"))
        reason = self.land.auto_disarm(now)
        if reason is not None:
            self.disarm(now, reason, out)

    def _navigate(self, now: float, out: list[Action]) -> None:
        if self.mode == Mode.TAKEOFF:
            if self.navigator.takeoff_done(self.kin, self.land.left_ground):
                self.set_mode(Mode.LOITER, now, target=self.navigator.hold_target)
        elif self.mode == Mode.RTL:
            self.navigator.rtl_progress(now, self.kin, self.home, out)

    # ------------------------------------------------------------- failsafes
    def _failsafes_step(self, now: float, out: list[Action]) -> None:
        inputs = self.inputs
        offboard_lost = self.intent == Mode.OFFBOARD and not inputs.offboard_signal(now)
        if offboard_lost and self.failsafe is None:
            # A mode fallback (failsafe.cpp checkModeFallback): a pilot may always take
            # over, so COM_FAIL_ACT_T's hold does not apply: COM_OBL_RC_ACT at once.
            action = offboard_loss_action(
                int(self.params["COM_OBL_RC_ACT"]), inputs.manual_signal(now)
            )
            self._start_failsafe(now, "offboard", action, out, delayed=False)
        nav_dll_act = int(self.params["NAV_DLL_ACT"])
        gcs_lost = nav_dll_act > 0 and self.in_air and not inputs.gcs_connected(now)
        if gcs_lost and (self.failsafe is None or self.failsafe.cause != "gcs"):
            self._start_failsafe(now, "gcs", gcs_loss_action(nav_dll_act), out, sticky=True)
        due = self.failsafes.due(now)
        if due is None:
            return
        if due.holds:  # the hold is over: PX4 notifies the worse action
            out.append(status_text(mavlink2.MAV_SEVERITY_CRITICAL, "Failsafe activated"))
        if due.action == DISARM:
            self.disarm(now, "failsafe", out)
        elif isinstance(due.action, Mode):
            self.set_mode(due.action, now, intent=False, out=out)

    def _start_failsafe(
        self,
        now: float,
        cause: str,
        action: FailsafeAction,
        out: list[Action],
        *,
        sticky: bool = False,
        delayed: bool = True,
    ) -> None:
        hold_time = self.params["COM_FAIL_ACT_T"]
        started = self.failsafes.start(
            now, cause, action, hold_time, sticky=sticky, delayed=delayed
        )
        if started is None:
            return
        # failsafe/framework.cpp, notifyUser (the cause goes out as an event only)
        if started.holds:
            text = f"Failsafe activated: entering Hold for {round(started.delay)} seconds"
        else:
            text = "Failsafe activated"
        out.append(status_text(mavlink2.MAV_SEVERITY_CRITICAL, text))
        self.log.add(now, f"failsafe {cause}")
        if started.holds:
            self.set_mode(Mode.LOITER if self.in_air else self.mode, now, intent=False, out=out)

    def _clear_failsafe(self, now: float) -> None:
        ended = self.failsafes.clear()
        if ended is None:
            return
        self.log.add(now, f"failsafe {ended.cause} cleared")
        self.set_mode(self.intent, now, intent=False)
