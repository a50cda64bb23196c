"""Has the vehicle left the ground since arming, and has it landed again?

A simplified ``src/modules/land_detector``: leaving the ground is a takeoff; ground
contact while not sinking, held for LAND_DETECT_S, is a landing (PX4 says "Landing
detected" then, and only then reports ON_GROUND). On it rest the commander's two
auto-disarm timers, COM_DISARM_PRFLT (armed, never took off) and COM_DISARM_LAND (landed).
"""

from __future__ import annotations

from dataclasses import dataclass

from .dynamics import Kin
from .params import ParamStore

#: ground contact this long = landed. PX4's multicopter land detector needs ground
#: contact, then "maybe landed", then LNDMC_TRIG_TIME; on SIH it reports ON_GROUND 2.5
#: to 9 s after touchdown, while its EKF's vertical speed settles (docs/px4-conformance.md,
#: "takeoff and land")
LAND_DETECT_S = 4.0
SINK_RATE_MAX = 0.05  # m/s: on the ground and sinking slower than this = touched down
TAKEOFF = "takeoff"
LANDING = "landing"


@dataclass
class LandDetector:
    """Ground contact since arming: lift-off seen, touchdown, and the landing detected."""

    params: ParamStore
    arm_time: float = 0.0
    left_ground: bool = False
    ground_since: float | None = None
    landed_at: float | None = None

    def reset(self, now: float) -> None:
        """Arming starts a new flight."""
        self.arm_time = now
        self.left_ground = False
        self.ground_since = None
        self.landed_at = None

    @property
    def airborne(self) -> bool:
        """Lifted off and no landing detected since."""
        return self.left_ground and self.landed_at is None

    def update(self, now: float, kin: Kin) -> str | None:
        """Follow the point mass; TAKEOFF or LANDING when PX4 would detect one now."""
        if not kin.on_ground:
            took_off = not self.left_ground or self.landed_at is not None
            self.left_ground = True
            self.ground_since = None
            self.landed_at = None
            return TAKEOFF if took_off else None
        if self.left_ground and self.ground_since is None and kin.vz >= -SINK_RATE_MAX:
            self.ground_since = now
        if (
            self.landed_at is None
            and self.ground_since is not None
            and now - self.ground_since >= LAND_DETECT_S
        ):
            self.landed_at = now
            return LANDING
        return None

    def auto_disarm(self, now: float) -> str | None:
        """Why the commander disarms now by itself, or None."""
        if not self.left_ground:
            if now - self.arm_time > self.params["COM_DISARM_PRFLT"] > 0:
                return "auto preflight disarming"
            return None
        if self.landed_at is None:
            return None
        if now - self.landed_at >= self.params["COM_DISARM_LAND"] >= 0:
            return "landing"
        return None
