"""What a person (terminal, dashboard) or a subscriber (MQTT) sees of a flight.

The flight loop publishes one immutable :class:`SwarmSnapshot` per display tick;
consumers never touch the live vehicle states, so a slow consumer can drop snapshots
but never delay a setpoint. Besides the telemetry, a snapshot carries what the control
law made of it at its last step: each vehicle's force-field terms (the names of
:data:`swarm_ctl.control.TERMS`), its velocity setpoint, and the virtual nodes, so a
viewer can draw why every vehicle moves the way it does. It also says which leg of
the mission's route is flown and where that leg's target is now (a moving or followed
target is not where the mission file starts it), so a viewer draws the live target.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

if TYPE_CHECKING:
    from swarm_ctl.control import StepResult
    from swarm_ctl.mavlink.fleet import FleetState

FloatArray = NDArray[np.float64]

#: MAV_LANDED_STATE as an operator reads it.
LANDED = {
    mavlink2.MAV_LANDED_STATE_ON_GROUND: "on ground",
    mavlink2.MAV_LANDED_STATE_IN_AIR: "in air",
    mavlink2.MAV_LANDED_STATE_TAKEOFF: "takeoff",
    mavlink2.MAV_LANDED_STATE_LANDING: "landing",
}


@dataclass(frozen=True)
class VehicleView:
    """One vehicle as the ground station currently knows it (mission frame, metres)."""

    vehicle_id: int  # the mission's id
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
    landed: str = "unknown"  # PX4's landed state: "on ground", "in air", "takeoff", "landing"
    link_age: float = math.inf  # vehicle seconds since anything was heard from it
    vx_cmd: float = 0.0  # the horizontal velocity setpoint last sent, m/s
    vy_cmd: float = 0.0
    #: force-field term name → (x, y) acceleration [m/s²] at the last control step,
    #: unsaturated (the setpoint rule saturates their sum); empty outside formation
    forces: Mapping[str, tuple[float, float]] = field(default_factory=dict)


@dataclass(frozen=True)
class SwarmSnapshot:
    """The whole swarm at one instant of vehicle time ``t`` (seconds since start)."""

    t: float
    phase: str  # "connect", "arm", "climb", "formation", "hold", "land", "done", "abort"
    leader_vehicle_id: int | None
    formation_error: float  # mean distance of followers to their nodes, metres
    distance_to_target: float  # leader to target, metres
    alpha: float  # orientation error α [rad]
    vehicles: tuple[VehicleView, ...] = field(default_factory=tuple)
    message: str = ""  # last notable event, for the status line
    #: the formation's virtual nodes (x, y) in line order, at the last control step
    nodes: tuple[tuple[float, float], ...] = field(default_factory=tuple)
    #: the flown leg's target now (x, y) [m], NaN while unknown (a followed target
    #: not heard yet); its velocity [m/s], zero for a fixed one
    target: tuple[float, float] = (math.nan, math.nan)
    target_velocity: tuple[float, float] = (0.0, 0.0)
    leg: int = 0  # the leg flown (0-based, as the flight log's ``leg`` fields)
    legs: int = 1  # how many legs the mission's route has


def vehicle_views(
    fleet: FleetState,
    vehicle_ids: Sequence[int],
    *,
    now: float,
    link_timeout: float,
    phase: str,
    law: StepResult | None,
    target: tuple[float, float],
    drops: Mapping[int, str],
    message: str,
    v_cmd: FloatArray | None = None,
    steering: bool = True,
    target_velocity: tuple[float, float] = (0.0, 0.0),
    leg: int = 0,
    legs: int = 1,
) -> SwarmSnapshot:
    """A snapshot of the fleet's telemetry arrays (rows named by ``vehicle_ids``) and
    of the control law's last step ``law`` when there was one: leader, α, formation
    error, and (while the law is ``steering``) each vehicle's terms and the nodes;
    ``target`` (and ``target_velocity``) is leg ``leg``'s target now."""
    leader = law.leader if law is not None else -1
    formation_error = law.formation_error if law is not None else math.inf
    alpha = law.alpha if law is not None else 0.0
    terms = law.terms if law is not None and steering else None
    nodes = law.nodes if law is not None and steering else None
    pos, vel, alt = fleet.pos, fleet.vel, fleet.alt
    link, loss = fleet.link_ok(now, link_timeout), fleet.loss()
    cmd = np.zeros((fleet.n, 2)) if v_cmd is None else np.asarray(v_cmd, dtype=float)
    per_term = {} if terms is None else {name: terms[name].tolist() for name in terms}

    def forces(i: int) -> dict[str, tuple[float, float]]:
        return {name: (rows[i][0], rows[i][1]) for name, rows in per_term.items()}

    def role(i: int) -> str:
        return "leader" if i == leader else ("dropped" if i in drops else "follower")

    views = tuple(
        VehicleView(
            vehicle_id=int(vehicle_ids[i]),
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
            landed=LANDED.get(int(fleet.landed[i]), "unknown"),
            link_age=float(now - fleet.heard[i]),
            vx_cmd=float(cmd[i, 0]),
            vy_cmd=float(cmd[i, 1]),
            forces=forces(i),
        )
        for i in range(fleet.n)
    )
    dist = float(np.hypot(*(pos[leader] - np.asarray(target)))) if leader >= 0 else math.nan
    return SwarmSnapshot(
        t=now,
        phase=phase,
        leader_vehicle_id=int(vehicle_ids[leader]) if leader >= 0 else None,
        formation_error=formation_error,
        distance_to_target=dist,
        alpha=alpha,
        vehicles=views,
        message=message,
        nodes=() if nodes is None else tuple((float(x), float(y)) for x, y in nodes),
        target=(float(target[0]), float(target[1])),
        target_velocity=(float(target_velocity[0]), float(target_velocity[1])),
        leg=leg,
        legs=legs,
    )
