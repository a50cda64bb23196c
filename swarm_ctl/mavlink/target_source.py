"""A followed target: the position another MAVLink system reports on a link.

A ground vehicle, a boat or a tracker that the swarm follows (a mission's
``target: {follow: {link, system_id}}``) is not flown: nothing is sent to it, and
nothing of it enters the fleet's state. Its GLOBAL_POSITION_INT is projected into the
mission frame around ``home`` with PX4's own projection (:mod:`swarm_ctl.mavlink.geo`);
without one for a while, its LOCAL_POSITION_NED is taken as already in that frame (a
system whose EKF origin is the mission's home). Velocities are the message's own.
"""

from __future__ import annotations

import asyncio
import math
from typing import Any

import numpy as np

from swarm_ctl.control.target import TargetState
from swarm_ctl.mavlink.geo import MapProjection

#: A LOCAL_POSITION_NED counts only when no GLOBAL_POSITION_INT came for this long [s]:
#: a system sending both is followed on the global one, in the mission's projection.
GLOBAL_PREFERRED_FOR = 2.0
#: Between reports the target is moved on by its velocity, for at most this long [s].
EXTRAPOLATE_MAX = 1.0


class FollowedTarget:
    """The latest position and velocity of ``system_id``, and when it was heard."""

    def __init__(self, system_id: int, home: tuple[float, float]) -> None:
        self.system_id = system_id
        self.projection = MapProjection(home[0], home[1])
        self.position = np.full(2, np.nan)
        self.velocity = np.zeros(2)
        self.heard = -math.inf  # vehicle time of the last position
        self._global_heard = -math.inf
        self.messages = 0
        self.first = asyncio.Event()  # set at the first position

    def apply(self, msg: Any, now: float) -> None:
        """Fold in one message from the link (others' messages are ignored)."""
        if msg.get_srcSystem() != self.system_id:
            return
        kind = msg.get_type()
        if kind == "GLOBAL_POSITION_INT":
            north, east = self.projection.project(msg.lat * 1e-7, msg.lon * 1e-7)
            self._take(now, (east, north), (msg.vy / 100.0, msg.vx / 100.0))  # cm/s N, E
            self._global_heard = now
        elif kind == "LOCAL_POSITION_NED" and now - self._global_heard > GLOBAL_PREFERRED_FOR:
            self._take(now, (msg.y, msg.x), (msg.vy, msg.vx))

    def _take(self, now: float, pos: tuple[float, float], vel: tuple[float, float]) -> None:
        if not all(map(math.isfinite, (*pos, *vel))):
            return
        self.position = np.array(pos, dtype=np.float64)
        self.velocity = np.array(vel, dtype=np.float64)
        self.heard = now
        self.messages += 1
        self.first.set()

    def state(self, now: float, timeout: float) -> TargetState | None:
        """The target now, moved on by its velocity since it was heard (at most
        :data:`EXTRAPOLATE_MAX`); None when it was not heard for ``timeout`` seconds (or
        never): the source is lost."""
        age = now - self.heard
        if not self.first.is_set() or not age <= timeout:
            return None
        ahead = min(max(age, 0.0), EXTRAPOLATE_MAX)
        return TargetState(self.position + ahead * self.velocity, self.velocity.copy())
