"""What a person (terminal, dashboard) or a subscriber (MQTT) sees of a flight.

The flight loop publishes one immutable :class:`SwarmSnapshot` per display tick;
consumers never touch the live vehicle states, so a slow consumer can drop snapshots
but never delay a setpoint.
"""

from __future__ import annotations

from dataclasses import dataclass, field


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
