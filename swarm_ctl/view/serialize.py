"""The JSON a viewer sends: one scene per flight, snapshots, events (dashboard, MQTT).

One schema for every consumer, shipped as JSON Schema files in ``view/schema/``
(:func:`schema` loads them). Field names carry their units (``x_m``, ``vx_m_s``,
``alpha_rad``) so a reader never guesses. JSON has no NaN or infinity: every
non-finite float becomes ``null``. Metres, speeds and forces are rounded to the
millimetre (angles to 1e-5 rad): finer digits are noise and would double the size
of a 250-vehicle frame.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

if TYPE_CHECKING:
    from swarm_ctl.mission import Leg, Mission, ObstacleSpec
    from swarm_ctl.view.snapshot import SwarmSnapshot, VehicleView

Mode = Literal["fly", "watch", "replay"]
#: The schema files of ``swarm_ctl/view/schema/`` (``NAME.schema.json``).
SCHEMAS = ("scene", "snapshot", "event", "dashboard")
#: Keys of an event that its ``fields`` may not overwrite (they get a trailing ``_``).
EVENT_RESERVED = frozenset({"type", "t_s", "kind"})

_M = 3  # decimals of metres, m/s, m/s², seconds
_RAD = 5  # decimals of radians
_FRACTION = 4  # decimals of fractions (battery, loss)


@dataclass(frozen=True)
class Background:
    """An image under the map (served by the dashboard), placed by two corners."""

    url: str
    corner_sw_m: tuple[float, float]
    corner_ne_m: tuple[float, float]


def num(value: float | None, decimals: int = _M) -> float | None:
    """``value`` rounded, or None when it is missing or not finite."""
    if value is None or not math.isfinite(value):
        return None
    return round(value, decimals)


def _xy(x: float, y: float, decimals: int = _M) -> list[float | None]:
    return [num(x, decimals), num(y, decimals)]


def vehicle(v: VehicleView) -> dict[str, Any]:
    """One vehicle of a snapshot."""
    return {
        "vehicle_id": v.vehicle_id,
        "role": v.role,
        "mode": v.mode,
        "armed": v.armed,
        "link_ok": v.link_ok,
        "x_m": num(v.x),
        "y_m": num(v.y),
        "alt_m": num(v.alt),
        "vx_m_s": num(v.vx),
        "vy_m_s": num(v.vy),
        "speed_m_s": num(math.hypot(v.vx, v.vy)),
        "battery_fraction": num(v.battery, _FRACTION),
        "loss_fraction": num(v.loss, _FRACTION),
        "rtt_s": num(v.rtt, _FRACTION),
        "drop_reason": v.drop_reason,
        "landed_state": v.landed,
        "link_age_s": num(v.link_age, _FRACTION),
        "setpoint_m_s": _xy(v.vx_cmd, v.vy_cmd),
        "forces_m_s2": {name: _xy(fx, fy) for name, (fx, fy) in v.forces.items()},
    }


def snapshot(snap: SwarmSnapshot) -> dict[str, Any]:
    """The swarm at one instant (``type: snapshot``)."""
    return {
        "type": "snapshot",
        "t_s": num(snap.t),
        "phase": snap.phase,
        "leader_id": snap.leader_vehicle_id,
        "formation_error_m": num(snap.formation_error),
        "alpha_rad": num(snap.alpha, _RAD),
        "distance_to_target_m": num(snap.distance_to_target),
        "message": snap.message,
        "nodes_m": [_xy(x, y) for x, y in snap.nodes],
        "target_m": _xy(*snap.target),
        "target_velocity_m_s": _xy(*snap.target_velocity),
        "leg": snap.leg,
        "leg_count": snap.legs,
        "vehicles": [vehicle(v) for v in snap.vehicles],
    }


def _motion(leg: Leg) -> str:
    if leg.follow is not None:
        return "follow"
    if leg.track is not None:
        return "track" if len(leg.track) > 1 else "fixed"
    return "velocity" if leg.velocity is not None and any(leg.velocity) else "fixed"


def legs(mission: Mission) -> list[dict[str, Any]]:
    """Every leg of the route as a viewer draws it before it is flown: where its target
    starts (null for a followed one, known only live), how it moves, and a track's
    waypoints."""
    out = []
    for leg in mission.route:
        start = leg.start
        out.append(
            {
                "target_m": None if start is None else _xy(*start),
                "approach_angle_rad": num(leg.approach_angle, _RAD),
                "reach_radius_m": num(leg.reach_radius),
                "motion": _motion(leg),
                "velocity_m_s": None if leg.velocity is None else _xy(*leg.velocity),
                "track_m": [_xy(*w.position) for w in leg.track or ()],
            }
        )
    return out


def _obstacle(spec: ObstacleSpec) -> dict[str, Any]:
    if spec.circle is not None:
        c = spec.circle
        return {"circle": {"center_m": _xy(*c.center), "radius_m": num(c.radius)}}
    assert spec.polyline is not None
    return {"polyline": {"points_m": [_xy(x, y) for x, y in spec.polyline.points]}}


def scene(
    mission: Mission,
    mode: Mode = "fly",
    commands_allowed: bool = False,
    background: Background | None = None,
) -> dict[str, Any]:
    """What does not change during a flight: frame, target, formation, obstacles, fence."""
    fence = mission.flight.geofence
    polygon = None if fence.polygon is None else [_xy(x, y) for x, y in fence.polygon]
    return {
        "type": "scene",
        "mission": mission.name,
        "mode": mode,
        "commands_allowed": commands_allowed,
        "home": {
            "lat_deg": mission.home.lat,
            "lon_deg": mission.home.lon,
            "alt_m": mission.home.alt,
        },
        # the first leg's target where it starts (kept for older readers: the live
        # target is in each snapshot, every leg in ``legs``)
        "target_m": _xy(*mission.control_params.target),
        "approach_angle_rad": num(mission.route[0].approach_angle, _RAD),
        "reach_radius_m": num(mission.route[0].reach_radius),
        "spacing_m": num(mission.formation.spacing),
        "active_radius_m": num(mission.formation.spacing / 2.0),
        "shape": mission.formation.shape,
        "formation_angle_rad": num(mission.formation.angle, _RAD),
        "safety_radius_m": num(mission.safety_radius),
        "obstacles": [_obstacle(o) for o in mission.obstacles],
        "geofence": {
            "polygon_m": polygon,
            "min_alt_m": num(fence.min_alt),
            "max_alt_m": num(fence.max_alt),
        },
        "vehicle_ids": mission.vehicle_ids(),
        "legs": legs(mission),
        "background": None
        if background is None
        else {
            "url": background.url,
            "corner_sw_m": _xy(*background.corner_sw_m),
            "corner_ne_m": _xy(*background.corner_ne_m),
        },
    }


def jsonable(value: Any) -> Any:
    """Plain JSON of a flight-log field: numpy to Python, non-finite floats to None.

    Anything else unknown becomes its ``str``: an event must never fail to serialise.
    """
    if isinstance(value, np.generic | np.ndarray):
        value = value.tolist()
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, str | int | bool) or value is None:
        return value
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        return [jsonable(v) for v in value]
    return str(value)


def event(kind: str, t: float, fields: Mapping[str, Any]) -> dict[str, Any]:
    """One flight-log event (``type: event``) with its fields as the log writes them."""
    out: dict[str, Any] = {"type": "event", "t_s": num(t), "kind": kind}
    for key, value in fields.items():
        name = f"{key}_" if key in EVENT_RESERVED else str(key)
        out[name] = jsonable(value)
    return out


def dumps(message: Mapping[str, Any]) -> str:
    """Compact JSON text; refuses NaN (the serialisers above never produce one)."""
    return json.dumps(message, separators=(",", ":"), ensure_ascii=False, allow_nan=False)


def schema(name: str) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of one message family, e.g. ``"snapshot"``."""
    if name not in SCHEMAS:
        raise ValueError(f"no schema {name!r}; there are {', '.join(SCHEMAS)}")
    text = resources.files("swarm_ctl.view") / "schema" / f"{name}.schema.json"
    loaded: dict[str, Any] = json.loads(text.read_text(encoding="utf-8"))
    return loaded
