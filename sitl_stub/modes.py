"""PX4 flight modes as a ground station sees them: custom_mode and base_mode encoding.

PX4 packs its mode into HEARTBEAT.custom_mode as ``main << 16 | sub << 24``. Its
base_mode flags follow the mode's control flags (``src/modules/mavlink/streams/
HEARTBEAT.hpp``: manual input → MANUAL_INPUT, attitude control → STABILIZE, auto →
AUTO | GUIDED | STABILIZE; ``ModeUtil/control_mode.cpp`` sets them per mode), so OFFBOARD
is STABILIZE once a setpoint has arrived (its flags are the last setpoint's), and nothing
before. DO_SET_MODE carries
the same numbers in param2 (main) and param3 (sub).
"""

from __future__ import annotations

from enum import Enum, IntEnum

from pymavlink.dialects.v20 import common as mavlink2


class Main(IntEnum):
    """PX4_CUSTOM_MAIN_MODE_*."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7


class AutoSub(IntEnum):
    """PX4_CUSTOM_SUB_MODE_AUTO_*."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6


_STABILIZE = mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED
_GUIDED = mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED
_AUTO = mavlink2.MAV_MODE_FLAG_AUTO_ENABLED
_MANUAL_INPUT = mavlink2.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED


class Mode(Enum):
    """The modes the stub flies; value = (main, sub)."""

    MANUAL = (Main.MANUAL, 0)
    ALTCTL = (Main.ALTCTL, 0)
    POSCTL = (Main.POSCTL, 0)
    STABILIZED = (Main.STABILIZED, 0)
    ACRO = (Main.ACRO, 0)
    OFFBOARD = (Main.OFFBOARD, 0)
    TAKEOFF = (Main.AUTO, AutoSub.TAKEOFF)
    LOITER = (Main.AUTO, AutoSub.LOITER)
    MISSION = (Main.AUTO, AutoSub.MISSION)
    RTL = (Main.AUTO, AutoSub.RTL)
    LAND = (Main.AUTO, AutoSub.LAND)

    @property
    def label(self) -> str:
        """PX4's name for the mode, e.g. ``AUTO.LOITER``."""
        main, sub = self.value
        if main == Main.AUTO:
            return f"AUTO.{AutoSub(sub).name}"
        return Main(main).name

    @property
    def ui_name(self) -> str:
        """The name PX4's refusals use (``mode_util::nav_state_names``), e.g. ``Position``."""
        return _UI_NAMES[self]

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode for this mode."""
        main, sub = self.value
        return (int(main) << 16) | (int(sub) << 24)

    def base_mode(self, armed: bool, setpoint_seen: bool = False) -> int:
        """HEARTBEAT.base_mode: custom-mode flag, armed flag and the mode's control flags
        (OFFBOARD controls the attitude once a setpoint has been seen)."""
        main = self.value[0]
        flags = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if armed:
            flags |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        if main == Main.AUTO:
            flags |= _AUTO | _GUIDED | _STABILIZE
        elif main == Main.OFFBOARD:
            flags |= _STABILIZE if setpoint_seen else 0
        elif main == Main.ACRO:
            flags |= _MANUAL_INPUT  # rates only: no attitude control
        else:  # MANUAL, STABILIZED, ALTCTL, POSCTL: the multicopter holds its attitude
            flags |= _MANUAL_INPUT | _STABILIZE
        return int(flags)


_BY_VALUE = {m.value: m for m in Mode}
_UI_NAMES = {
    Mode.MANUAL: "Manual",
    Mode.ALTCTL: "Altitude",
    Mode.POSCTL: "Position",
    Mode.STABILIZED: "Stabilized",
    Mode.ACRO: "Acro",
    Mode.OFFBOARD: "Offboard",
    Mode.TAKEOFF: "Takeoff",
    Mode.LOITER: "Hold",
    Mode.MISSION: "Mission",
    Mode.RTL: "Return",
    Mode.LAND: "Land",
}


def from_custom(main: int, sub: int) -> Mode | None:
    """The Mode for DO_SET_MODE's (main, sub), or None for a mode the stub does not fly.

    PX4 treats a non-AUTO main mode's sub mode as irrelevant, so it is ignored here too;
    AUTO with sub mode 0 is AUTO.MISSION (``Commander.cpp``, ``handle_command``).
    """
    if main != Main.AUTO:
        sub = 0
    elif sub == 0:
        sub = AutoSub.MISSION
    return _BY_VALUE.get((main, sub))


def from_base_mode(base_mode: int) -> Mode | None:
    """DO_SET_MODE without CUSTOM_MODE_ENABLED: the mode PX4 reads from the base flags."""
    if base_mode & _AUTO:
        return Mode.MISSION
    if base_mode & _MANUAL_INPUT:
        if base_mode & _GUIDED:
            return Mode.POSCTL
        return Mode.STABILIZED if base_mode & _STABILIZE else Mode.MANUAL
    return None


def split_custom_mode(custom_mode: int) -> tuple[int, int]:
    """HEARTBEAT / SET_MODE custom_mode as PX4's (main, sub)."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


def decode_custom_mode(custom_mode: int) -> Mode | None:
    """Inverse of Mode.custom_mode (for tests and tools)."""
    return from_custom(*split_custom_mode(custom_mode))
