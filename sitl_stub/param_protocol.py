"""The PARAM_* micro-protocol: list, read and set, each answered with PARAM_VALUE.

As ``src/modules/mavlink/mavlink_parameters.cpp``: a list request may be broadcast, a
read or set must name this vehicle, an unknown name or a set of the wrong type is ignored
without an answer, and a set is answered with the value now held: twice when it changed
the value (the reply, then PX4's notice of the changed parameter to every link). Values
are stored as sent: PX4 does not hold a value to the range its parameter documentation
gives (MPC_ACC_HOR_MAX 50 reads back 50); the modules that use one may clamp it.
"""

from __future__ import annotations

import math
from typing import Any

from .actions import Action, Out
from .commander import Commander
from .params import SPECS, decode, encode
from .vehicle_config import VehicleConfig


class ParamProtocol:
    """Serves one vehicle's parameters; a change is logged and re-guides the vehicle."""

    def __init__(self, cfg: VehicleConfig, commander: Commander) -> None:
        self.cfg = cfg
        self.commander = commander
        self.params = commander.params

    def handle(self, msg: Any, now: float) -> list[Action]:
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            if msg.target_system not in (0, self.cfg.sysid):
                return []
            return [self._value(index) for index in range(len(self.params))]
        if not self.cfg.addressed(msg.target_system, msg.target_component):
            return []
        if kind == "PARAM_REQUEST_READ":
            return self._read(msg)
        if kind == "PARAM_SET":
            return self._set(msg, now)
        return []

    def _read(self, msg: Any) -> list[Action]:
        by_name = msg.param_index < 0
        index = self.params.index(msg.param_id) if by_name else msg.param_index
        if index is None or not 0 <= index < len(self.params):
            return []
        return [self._value(index)]

    def _set(self, msg: Any, now: float) -> list[Action]:
        index = self.params.index(msg.param_id)
        if index is None:
            return []
        spec = SPECS[index]
        if msg.param_type != spec.type:
            self.commander.log.add(now, f"param {spec.name}: type mismatch, ignored")
            return []
        value = decode(spec, msg.param_value)
        if not math.isfinite(value) or value == self.params[spec.name]:
            return [self._value(index)]
        self.params.set(spec.name, value)
        self.commander.log.add(now, f"param {spec.name}={value:g}")
        self.commander.guide()
        return [self._value(index), self._value(index)]

    def _value(self, index: int) -> Out:
        spec = SPECS[index]
        return Out(
            "PARAM_VALUE",
            {
                "param_id": spec.name.encode(),
                "param_value": encode(spec, self.params.values[index]),
                "param_type": spec.type,
                "param_count": len(self.params),
                "param_index": index,
            },
        )
