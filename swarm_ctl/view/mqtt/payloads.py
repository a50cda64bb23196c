"""The MQTT payloads, built on :mod:`swarm_ctl.view.serialize` (and read back into snapshots).

A vehicle state is the snapshot's vehicle object as ``serialize.vehicle`` writes it,
plus where that is on the Earth; the formation message is the snapshot without its
vehicles; events are ``serialize.event``; the status carries ``serialize.scene``. Their
schema is ``view/schema/mqtt.schema.json``. The way back (:func:`swarm_snapshot`) lets
a remote dashboard feed a :class:`~swarm_ctl.view.dashboard.Dashboard` exactly what the
flight's own dashboard would have had, to the millimetre the JSON keeps.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterable, Mapping
from importlib import resources
from typing import Any, Literal

from swarm_ctl.mavlink.geo import MapProjection
from swarm_ctl.view import serialize
from swarm_ctl.view.snapshot import SwarmSnapshot, VehicleView

Status = Literal["online", "done", "aborted", "offline"]
_DEG = 7  # decimals of degrees: 1e-7° is ~1 cm, MAVLink's own resolution (degE7)


def schema() -> dict[str, Any]:
    """The JSON Schema of the MQTT payloads (it refers to the scene/snapshot/event ones)."""
    text = resources.files("swarm_ctl.view").joinpath("schema", "mqtt.schema.json")
    loaded: dict[str, Any] = json.loads(text.read_text(encoding="utf-8"))
    return loaded


class Geo:
    """Mission frame → latitude, longitude, altitude AMSL, around the mission's home."""

    def __init__(self, home_lat: float, home_lon: float, home_alt: float) -> None:
        self._projection = MapProjection(home_lat, home_lon)
        self._home_alt = home_alt

    def __call__(self, x: float, y: float, alt: float) -> dict[str, float | None]:
        if math.isfinite(x) and math.isfinite(y):
            lat, lon = self._projection.reproject(y, x)  # north = y, east = x
        else:
            lat = lon = math.nan
        return {
            "lat_deg": serialize.num(lat, _DEG),
            "lon_deg": serialize.num(lon, _DEG),
            "alt_amsl_m": serialize.num(self._home_alt + alt),
        }


def state(snap: SwarmSnapshot, v: VehicleView, geo: Geo) -> dict[str, Any]:
    """One vehicle's state message."""
    return {
        "type": "state",
        "t_s": serialize.num(snap.t),
        "leader": v.vehicle_id == snap.leader_vehicle_id,
        "geo": geo(v.x, v.y, v.alt),
        "vehicle": serialize.vehicle(v),
    }


def formation(snap: SwarmSnapshot) -> dict[str, Any]:
    """The formation message: the snapshot without its vehicles (but naming them)."""
    out = serialize.snapshot(dataclasses.replace(snap, vehicles=()))
    del out["vehicles"]
    out["type"] = "formation"
    out["vehicle_ids"] = [v.vehicle_id for v in snap.vehicles]
    return out


def status(
    scene: Mapping[str, Any], state: Status, run_id: str, reason: str | None = None
) -> dict[str, Any]:
    """The retained status message of one publisher's flight."""
    return {
        "type": "status",
        "mission": scene["mission"],
        "state": state,
        "run_id": run_id,
        "reason": reason,
        "scene": dict(scene),
    }


# -- the way back: JSON to the snapshot a Dashboard takes -------------------------------


def _float(value: Any) -> float:
    return math.nan if value is None else float(value)


def _xy(pair: Any) -> tuple[float, float]:
    return _float(pair[0]), _float(pair[1])


def vehicle_view(v: Mapping[str, Any]) -> VehicleView:
    """The :class:`VehicleView` that ``serialize.vehicle`` turned into ``v``."""
    vx_cmd, vy_cmd = _xy(v["setpoint_m_s"])
    battery = v["battery_fraction"]
    return VehicleView(
        vehicle_id=int(v["vehicle_id"]),
        mode=str(v["mode"]),
        armed=bool(v["armed"]),
        link_ok=bool(v["link_ok"]),
        x=_float(v["x_m"]),
        y=_float(v["y_m"]),
        alt=_float(v["alt_m"]),
        vx=_float(v["vx_m_s"]),
        vy=_float(v["vy_m_s"]),
        battery=None if battery is None else float(battery),
        role=str(v["role"]),
        loss=_float(v["loss_fraction"]),
        rtt=_float(v["rtt_s"]),
        drop_reason=str(v["drop_reason"]),
        landed=str(v["landed_state"]),
        link_age=_float(v["link_age_s"]),
        vx_cmd=vx_cmd,
        vy_cmd=vy_cmd,
        forces={str(name): _xy(xy) for name, xy in v["forces_m_s2"].items()},
    )


def swarm_snapshot(form: Mapping[str, Any], states: Iterable[Mapping[str, Any]]) -> SwarmSnapshot:
    """The snapshot a formation message and its vehicles' state messages describe."""
    leader = form["leader_id"]
    return SwarmSnapshot(
        t=_float(form["t_s"]),
        phase=str(form["phase"]),
        leader_vehicle_id=None if leader is None else int(leader),
        formation_error=_float(form["formation_error_m"]),
        distance_to_target=_float(form["distance_to_target_m"]),
        alpha=_float(form["alpha_rad"]),
        vehicles=tuple(vehicle_view(s["vehicle"]) for s in states),
        message=str(form["message"]),
        nodes=tuple(_xy(xy) for xy in form["nodes_m"]),
        # absent from a publisher older than legs: unknown target, one leg
        target=_xy(form.get("target_m") or (None, None)),
        target_velocity=_xy(form.get("target_velocity_m_s") or (0.0, 0.0)),
        leg=int(form.get("leg", 0)),
        legs=int(form.get("leg_count", 1)),
    )
