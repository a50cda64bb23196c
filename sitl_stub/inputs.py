"""What the ground station and the pilot last sent, and whether each stream is still alive.

PX4's commander judges each link by the age of its last message: a GCS heartbeat within
COM_DL_LOSS_T, MANUAL_CONTROL within COM_RC_LOSS_T (``rcAndDataLinkCheck.cpp``), a valid
offboard setpoint within COM_OF_LOSS_T (``offboardCheck.cpp``, both in
``src/modules/commander/HealthAndArmingChecks/checks/``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .params import ParamStore
from .setpoints import Dropped, Setpoint

#: MANUAL_CONTROL x, y, z, r: pitch and roll ±1000, throttle 0..1000, yaw ±1000
Sticks = tuple[float, float, float, float]
CENTRED_STICKS: Sticks = (0.0, 0.0, 500.0, 0.0)


@dataclass
class Inputs:
    """The latest GCS heartbeat, sticks and valid setpoint, with their arrival times."""

    params: ParamStore
    last_gcs: float = -math.inf
    last_manual: float = -math.inf
    sticks: Sticks = CENTRED_STICKS
    last_setpoint: float = -math.inf
    setpoint: Setpoint | None = None
    setpoints_dropped: int = 0
    setpoints_accepted: int = 0

    def gcs_heartbeat(self, now: float) -> None:
        self.last_gcs = now

    def manual_control(self, now: float, sticks: Sticks) -> None:
        self.last_manual = now
        self.sticks = sticks

    def offboard_setpoint(self, now: float, parsed: Setpoint | Dropped) -> bool:
        """Record a parsed setpoint; True if it was valid (and so a proof of life)."""
        if isinstance(parsed, Dropped):
            self.setpoints_dropped += 1
            return False
        self.last_setpoint = now
        self.setpoint = parsed
        self.setpoints_accepted += 1
        return True

    def offboard_signal(self, now: float) -> bool:
        """A valid setpoint arrived within COM_OF_LOSS_T."""
        return now - self.last_setpoint <= self.params["COM_OF_LOSS_T"]

    def manual_signal(self, now: float) -> bool:
        """A MANUAL_CONTROL stream (RC or joystick) within COM_RC_LOSS_T."""
        return now - self.last_manual <= self.params["COM_RC_LOSS_T"]

    def gcs_connected(self, now: float) -> bool:
        """A GCS heartbeat within COM_DL_LOSS_T."""
        return now - self.last_gcs <= self.params["COM_DL_LOSS_T"]
