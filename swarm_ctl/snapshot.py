"""What a person (terminal, dashboard) or a subscriber (MQTT) sees of a flight.

The flight loop publishes one immutable :class:`SwarmSnapshot` per display tick;
consumers never touch the live vehicle states, so a slow consumer can drop snapshots
but never delay a setpoint.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from swarm_ctl.fleet import FleetState


@dataclass(frozen=True)
class VehicleView:
    """One vehicle as the ground station currently knows it (mission frame, metres)."""

    id: int
    mode: str  # PX4 mode name, e.g. "OFFBOARD", "AUTO.LAND"
    armed: bool
    link_ok: bool  # heard within the mission's link timeout
    x: float  # east
    y: float  # north
    alt: float  # above home
    vx: float
    vy: float
    battery: float | None  # remaining fraction 0..1, None if unknown
    role: str  # "leader", "follower", "dropped"
    loss: float = 0.0  # fraction of packets lost (sequence gaps)
    rtt: float = math.nan  # TIMESYNC round trip, vehicle seconds (NaN until measured)
    drop_reason: str = ""


@dataclass(frozen=True)
class SwarmSnapshot:
    """The whole swarm at one instant of vehicle time ``t`` (seconds since start)."""

    t: float
    phase: str  # "connect", "arm", "climb", "formation", "hold", "land", "done", "abort"
    leader_id: int | None
    formation_error: float  # mean distance of followers to their nodes, metres
    distance_to_target: float  # leader to target, metres
    alpha: float  # orientation error α [rad]
    vehicles: tuple[VehicleView, ...] = field(default_factory=tuple)
    message: str = ""  # last notable event, for the status line


def vehicle_views(
    fleet: FleetState,
    ids: Sequence[int],
    *,
    now: float,
    link_timeout: float,
    phase: str,
    leader: int,
    formation_error: float,
    alpha: float,
    target: tuple[float, float],
    drops: Mapping[int, str],
    message: str,
) -> SwarmSnapshot:
    """A snapshot of the fleet's telemetry arrays (rows → vehicles named by ``ids``)."""
    pos, vel, alt = fleet.pos, fleet.vel, fleet.alt
    link, loss = fleet.link_ok(now, link_timeout), fleet.loss()

    def role(i: int) -> str:
        return "leader" if i == leader else ("dropped" if i in drops else "follower")

    views = tuple(
        VehicleView(
            id=int(ids[i]),
            mode=fleet.mode(i),
            armed=bool(fleet.armed[i]),
            link_ok=bool(link[i]),
            x=float(pos[i, 0]),
            y=float(pos[i, 1]),
            alt=float(alt[i]),
            vx=float(vel[i, 0]),
            vy=float(vel[i, 1]),
            battery=None if math.isnan(fleet.battery[i]) else float(fleet.battery[i]),
            role=role(i),
            loss=float(loss[i]),
            rtt=float(fleet.rtt[i]),
            drop_reason=drops.get(i, ""),
        )
        for i in range(fleet.n)
    )
    dist = float(np.hypot(*(pos[leader] - np.asarray(target)))) if leader >= 0 else math.nan
    return SwarmSnapshot(
        t=now,
        phase=phase,
        leader_id=int(ids[leader]) if leader >= 0 else None,
        formation_error=formation_error,
        distance_to_target=dist,
        alpha=alpha,
        vehicles=views,
        message=message,
    )
