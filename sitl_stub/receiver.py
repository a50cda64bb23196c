"""Incoming messages routed as PX4's MAVLink receiver routes them.

One handler per message type (``src/modules/mavlink/mavlink_receiver.cpp``): heartbeats
and sticks refresh their links, setpoints go through PX4's rules, commands and
parameters have their own modules, and SETUP_SIGNING and TIMESYNC are answered here.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

from pymavlink.dialects.v20 import common as mavlink2

from . import setpoints
from .actions import Action, Out, SetSigning, status_text
from .commander import Commander
from .commands import CommandHandler
from .dynamics import Kin
from .modes import Mode, split_custom_mode
from .param_protocol import ParamProtocol
from .signing import is_blank
from .vehicle_config import VehicleConfig

Handler = Callable[[Any, tuple[int, int], float], list[Action]]


class Receiver:
    """Routes one vehicle's incoming messages to its commander; returns the replies."""

    #: message name -> handler method; nothing else is decoded
    ROUTES: ClassVar[dict[str, str]] = {
        "HEARTBEAT": "_heartbeat",
        "SET_POSITION_TARGET_LOCAL_NED": "_setpoint",
        "COMMAND_LONG": "_command",
        "COMMAND_INT": "_command",
        "SET_MODE": "_set_mode",
        "MANUAL_CONTROL": "_manual_control",
        "PARAM_REQUEST_LIST": "_param",
        "PARAM_REQUEST_READ": "_param",
        "PARAM_SET": "_param",
        "SETUP_SIGNING": "_setup_signing",
        "TIMESYNC": "_timesync",
    }

    def __init__(self, cfg: VehicleConfig, commander: Commander) -> None:
        self.cfg = cfg
        self.commander = commander
        self.commands = CommandHandler(cfg, commander)
        self.param_protocol = ParamProtocol(cfg, commander)
        self.handlers: dict[str, Handler] = {
            name: getattr(self, method) for name, method in self.ROUTES.items()
        }

    def handle(self, msg: Any, sender: tuple[int, int], now: float, kin: Kin) -> list[Action]:
        """React to one message from (system, component) ``sender``."""
        self.commander.observe(now, kin)
        handler = self.handlers.get(msg.get_type())
        return [] if handler is None else handler(msg, sender, now)

    def _heartbeat(self, msg: Any, sender: tuple[int, int], now: float) -> list[Action]:
        if msg.type == mavlink2.MAV_TYPE_GCS:
            self.commander.inputs.gcs_heartbeat(now)
        return []

    def _setpoint(self, msg: Any, sender: tuple[int, int], now: float) -> list[Action]:
        commander = self.commander
        cfg = self.cfg
        parsed = setpoints.parse(msg, cfg.sysid, cfg.compid, commander.kin.yaw)
        if commander.inputs.offboard_setpoint(now, parsed):
            commander.offboard_setpoint(now)
        return []

    def _command(self, msg: Any, sender: tuple[int, int], now: float) -> list[Action]:
        return self.commands.handle(msg, sender, now)

    def _set_mode(self, msg: Any, sender: tuple[int, int], now: float) -> list[Action]:
        if msg.target_system == self.cfg.sysid:
            main, sub = split_custom_mode(msg.custom_mode)
            self.commands.set_mode(msg.base_mode, main, sub, now)
        return []

    def _manual_control(self, msg: Any, sender: tuple[int, int], now: float) -> list[Action]:
        if msg.target in (0, self.cfg.sysid):
            self.commander.inputs.manual_control(now, (msg.x, msg.y, msg.z, msg.r))
            if self.commander.mode == Mode.POSCTL:
                self.commander.guide()
        return []

    def _param(self, msg: Any, sender: tuple[int, int], now: float) -> list[Action]:
        return self.param_protocol.handle(msg, now)

    def _setup_signing(self, msg: Any, sender: tuple[int, int], now: float) -> list[Action]:
        """Install or remove the key; refused while armed."""
        if msg.target_system != self.cfg.sysid:
            return []
        if self.commander.armed:
            text = "Signing key not changed: vehicle armed"
            return [status_text(mavlink2.MAV_SEVERITY_CRITICAL, text)]
        key = bytes(msg.secret_key)
        off = is_blank(key, int(msg.initial_timestamp))
        self.commander.log.add(now, "signing off" if off else "signing key installed")
        return [SetSigning(key, int(msg.initial_timestamp))]

    def _timesync(self, msg: Any, sender: tuple[int, int], now: float) -> list[Action]:
        """Answer a request (tc1 = 0) with our time in ns."""
        if msg.tc1 != 0:
            return []
        fields = {
            "tc1": int(now * 1e9),
            "ts1": msg.ts1,
            "target_system": sender[0],
            "target_component": sender[1],
        }
        return [Out("TIMESYNC", fields)]
