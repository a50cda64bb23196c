"""COMMAND_LONG and COMMAND_INT as PX4 answers them: a COMMAND_ACK per command (two for
DO_SET_MODE), refusals explained in a STATUSTEXT.

A command must name this system or all (0), and this component or all (0); any other is
ignored without an answer, and so is a capability request for another system
(``mavlink_receiver.cpp``, ``Commander::handle_command``). Arming, mode and navigation
commands follow ``handle_command`` in ``src/modules/commander/Commander.cpp``: a mode
change is always allowed while disarmed, a forced arm from MAVLink still runs the arming
checks (``arm(reason, cmd.from_external || !forced)``), and the texts are PX4's.
PX4-Autopilot main 02e73e3b6f answers DO_SET_MODE twice: first ACCEPTED, whatever the
outcome, then the commander's result (docs/px4-conformance.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import common as mavlink2

from .actions import Action, SendNow, SetInterval, command_ack, status_text
from .commander import Commander
from .modes import Main, Mode, from_base_mode, from_custom
from .vehicle_config import VehicleConfig

ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
UNSUPPORTED = mavlink2.MAV_RESULT_UNSUPPORTED
FAILED = mavlink2.MAV_RESULT_FAILED
DENIED = mavlink2.MAV_RESULT_DENIED
CRITICAL = mavlink2.MAV_SEVERITY_CRITICAL
INFO = mavlink2.MAV_SEVERITY_INFO
#: the source component whose refused mode changes PX4 explains in a STATUSTEXT
#: (``Commander.cpp``: ``printRejectMode`` only for MAV_COMP_ID_MISSIONPLANNER)
EXPLAINED_COMPONENT = mavlink2.MAV_COMP_ID_MISSIONPLANNER
ARMING_DENIED = "Arming denied: Resolve system health failures first"

#: MAV_CMD_COMPONENT_ARM_DISARM param2 that forces arming / disarming (MAVLink's magic)
FORCE_MAGIC = 21196
#: the only commands that may be sent to target_system 0
BROADCAST_COMMANDS = frozenset(
    {mavlink2.MAV_CMD_REQUEST_PROTOCOL_VERSION, mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES}
)
#: commands that ask for one message: which (None = the id in param1)
MESSAGE_REQUESTS: dict[int, int | None] = {
    mavlink2.MAV_CMD_REQUEST_MESSAGE: None,
    mavlink2.MAV_CMD_GET_HOME_POSITION: mavlink2.MAVLINK_MSG_ID_HOME_POSITION,
    mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
}


class CommandArgs(NamedTuple):
    """The command and the parameters the stub reads: 1-4 and 7 (COMMAND_INT's z)."""

    command: int
    param1: float
    param2: float
    param3: float
    param4: float
    param7: float


def as_int(value: float, default: int = -1) -> int:
    """A command parameter as an int; NaN (MAVSDK's "unset") and garbage give ``default``."""
    return round(value) if math.isfinite(value) and abs(value) < 2**31 else default


class CommandHandler:
    """Answers one vehicle's commands, acting through its commander."""

    def __init__(self, cfg: VehicleConfig, commander: Commander) -> None:
        self.cfg = cfg
        self.commander = commander
        self._handlers: dict[int, Callable[[CommandArgs, float, list[Action]], int]] = {
            mavlink2.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            mavlink2.MAV_CMD_DO_SET_MODE: self._do_set_mode,
            mavlink2.MAV_CMD_NAV_TAKEOFF: self._takeoff,
            mavlink2.MAV_CMD_NAV_LAND: self._land,
            mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH: self._return_to_launch,
            mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_message_interval,
            **{command: self._request_message for command in MESSAGE_REQUESTS},
        }

    def handle(self, msg: Any, requester: tuple[int, int], now: float) -> list[Action]:
        """The COMMAND_ACK (and the text that explains it), then whatever else the
        command asks for; nothing for a command meant for someone else."""
        command = msg.command
        if not self._target_ok(msg):
            return []
        param7 = msg.z if msg.get_type() == "COMMAND_INT" else msg.param7
        args = CommandArgs(command, msg.param1, msg.param2, msg.param3, msg.param4, param7)
        texts: list[Action] = []
        self._requester = requester
        handler = self._handlers.get(command)
        result = UNSUPPORTED if handler is None else handler(args, now, texts)
        acks = [command_ack(command, result, requester)]
        if command == mavlink2.MAV_CMD_DO_SET_MODE:
            acks.insert(0, command_ack(command, ACCEPTED, requester))
            return [acks[0], *texts, acks[1]]  # PX4's order: ACCEPTED, the reason, the result
        return [*acks, *texts]

    def set_mode(self, base_mode: int, main: int, sub: int, now: float) -> None:
        """SET_MODE: DO_SET_MODE's rule, with nothing sent back (SET_MODE has no ACK)."""
        self._set_mode(base_mode, main, sub, now, [])

    def _target_ok(self, msg: Any) -> bool:
        """This system or all (0), this component or all (0); the capability requests
        may name any component."""
        if msg.target_system not in (0, self.cfg.sysid):
            return False
        return msg.command in BROADCAST_COMMANDS or msg.target_component in (0, self.cfg.compid)

    _requester: tuple[int, int] = (0, 0)

    def _arm_disarm(self, args: CommandArgs, now: float, out: list[Action]) -> int:
        commander = self.commander
        forced = as_int(args.param2) == FORCE_MAGIC
        if args.param1 >= 0.5:
            if commander.armed:
                return ACCEPTED
            # from MAVLink the arming checks run even when forced (PX4 logs the detail
            # as an event; the STATUSTEXT only says to resolve the failures)
            refusal = commander.arming_refusal(now)
            if refusal:
                commander.log.add(now, refusal)
                out.append(status_text(CRITICAL, ARMING_DENIED))
                return TEMPORARILY_REJECTED
            commander.arm(now, out)
            return ACCEPTED
        if not commander.armed:
            return ACCEPTED
        if commander.in_air and not forced:
            out.append(status_text(CRITICAL, "Disarming denied: not landed"))
            return TEMPORARILY_REJECTED
        commander.disarm(now, "external command", out)
        return ACCEPTED

    def _do_set_mode(self, args: CommandArgs, now: float, out: list[Action]) -> int:
        base_mode, main, sub = as_int(args.param1), as_int(args.param2), as_int(args.param3)
        return self._set_mode(base_mode, main, sub, now, out)

    def _set_mode(self, base_mode: int, main: int, sub: int, now: float, out: list[Action]) -> int:
        """DO_SET_MODE's modes as PX4 decodes them (custom mode, else the base flags)."""
        if base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            mode = from_custom(main, sub)
            if mode is None:  # (PX4 also flies AUTO.FOLLOW_TARGET, PRECLAND, EXTERNALn)
                text = "Unsupported auto mode" if main == Main.AUTO else "Unsupported main mode"
                out.append(status_text(CRITICAL, text))
                return TEMPORARILY_REJECTED
        else:
            mode = from_base_mode(base_mode)
            if mode is None:
                out.append(status_text(CRITICAL, "Unsupported base mode"))
                return TEMPORARILY_REJECTED
        return self._switch(mode, now, out)

    def _switch(self, mode: Mode, now: float, out: list[Action], info: str | None = None) -> int:
        """Change mode: always while disarmed, else only into a mode that can run."""
        commander = self.commander
        reason = commander.mode_can_run(mode, now) if commander.armed else None
        if reason:
            commander.log.add(now, f"{mode.label} refused: {reason}")
            if self._requester[1] == EXPLAINED_COMPONENT:
                text = f"Switching to {mode.ui_name} is currently not available"
                out.append(status_text(CRITICAL, text))
            return TEMPORARILY_REJECTED
        if info:
            out.append(status_text(INFO, info))
        commander.set_mode(mode, now, out=out)
        return ACCEPTED

    def _takeoff(self, args: CommandArgs, now: float, out: list[Action]) -> int:
        """NAV_TAKEOFF: AUTO.TAKEOFF to param7 (AMSL) or MIS_TAKEOFF_ALT, on the ground or
        in the air (PX4 climbs or descends to it, then holds)."""
        commander = self.commander
        commander.navigator.set_takeoff_altitude(args.param7)
        if commander.mode == Mode.TAKEOFF:
            commander.reenter_mode(out)
            return ACCEPTED
        return self._switch(Mode.TAKEOFF, now, out)

    def _land(self, args: CommandArgs, now: float, out: list[Action]) -> int:
        return self._switch(Mode.LAND, now, out, "Landing at current position")

    def _return_to_launch(self, args: CommandArgs, now: float, out: list[Action]) -> int:
        return self._switch(Mode.RTL, now, out, "Returning to launch")

    def _set_message_interval(self, args: CommandArgs, now: float, out: list[Action]) -> int:
        """A stream's new interval; FAILED for one it cannot send, and for HEARTBEAT,
        whose rate PX4 does not let anyone change."""
        msgid, interval_us = as_int(args.param1), args.param2
        if msgid not in self.cfg.streamable or not math.isfinite(interval_us):
            return FAILED
        if msgid == mavlink2.MAVLINK_MSG_ID_HEARTBEAT:
            return FAILED
        if interval_us == 0:
            out.append(SetInterval(msgid, None))
        elif interval_us < 0:
            out.append(SetInterval(msgid, 0.0))
        else:
            out.append(SetInterval(msgid, interval_us * 1e-6))
        return ACCEPTED

    def _request_message(self, args: CommandArgs, now: float, out: list[Action]) -> int:
        msgid = MESSAGE_REQUESTS[args.command]
        if msgid is None:
            msgid = as_int(args.param1)
        if msgid not in self.cfg.requestable:
            return DENIED
        out.append(SendNow(msgid))
        return ACCEPTED
