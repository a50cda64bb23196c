"""Run metrics computed from a recorded trajectory, simulated or flown alike.

Only the :class:`~swarm_ctl.record.trajectory.Trajectory` (what the CSV holds), the
:class:`~swarm_ctl.control.ControlParams` and the safety radius are needed; the
formation is rebuilt with the core's own geometry, so the metrics judge a run against
the nodes the controller aimed at. The metrics and their definitions: ``docs/metrics.md``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from swarm_ctl.control import FORMATION_TOLERANCE, ControlParams, LeaderChanged, approach_error
from swarm_ctl.control.geometry import ObstacleSet, formation_nodes
from swarm_ctl.control.plane import to_complex
from swarm_ctl.record.trajectory import Trajectory

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class RouteTrace(NamedTuple):
    """Which leg each sample of a trajectory flew and where its target was then, so a
    run of several legs or a moving target is judged sample by sample against its own
    leg's formation and target (None in the functions below: one fixed target)."""

    leg: NDArray[np.int64]  # (T,)
    target: FloatArray  # (T, 2)
    params: tuple[ControlParams, ...]  # per leg

    def at(self, k: int) -> ControlParams:
        """Sample ``k``'s leg parameters with its target where it was."""
        params = self.params[int(self.leg[k])]
        aim = (float(self.target[k, 0]), float(self.target[k, 1]))
        return params if aim == params.target else dataclasses.replace(params, target=aim)


def _params_at(params: ControlParams, route: RouteTrace | None, k: int) -> ControlParams:
    return params if route is None else route.at(k)


def alpha_series(
    traj: Trajectory, params: ControlParams, route: RouteTrace | None = None
) -> FloatArray:
    """α(t) in radians for every sample (NaN where no leader is known)."""
    out = np.full(traj.t.size, np.nan)
    for k, lead in enumerate(traj.leader):
        if lead >= 0 and np.isfinite(traj.pos[k, lead]).all():
            out[k] = approach_error(complex(*traj.pos[k, lead]), _params_at(params, route, k))
    return out


def in_formation(traj: Trajectory, dropped: Mapping[int, float] | None) -> BoolArray:
    """(T, N): which vehicles count in the formation at each sample -- all, except a
    dropped vehicle (mission id → the time it left) from the time it left on."""
    mask = np.ones(traj.pos.shape[:2], dtype=bool)
    for j, vehicle in enumerate(traj.ids.tolist()):
        if dropped and vehicle in dropped:
            mask[:, j] = traj.t < dropped[vehicle]
    return mask


def formation_error_series(
    traj: Trajectory,
    params: ControlParams,
    members: BoolArray | None = None,
    route: RouteTrace | None = None,
) -> FloatArray:
    """Largest node-to-nearest-vehicle distance per sample (inf without a leader), the
    formation being the ``members`` (T, N) of each sample (default: every vehicle)."""
    out = np.full(traj.t.size, np.inf)
    for k, lead in enumerate(traj.leader):
        known = np.isfinite(traj.pos[k]).all(axis=1)
        if members is not None:
            known &= members[k]
        if lead < 0 or not known[lead]:
            continue
        pts = traj.pos[k][known]
        here = _params_at(params, route, k)
        nodes = formation_nodes(complex(*traj.pos[k, lead]), int(known.sum()), here)
        if pts.shape[0] > 64:
            dist, _ = cKDTree(pts).query(nodes)
        else:
            diff = nodes[:, None, :] - pts[None, :, :]
            dist = np.sqrt((diff**2).sum(axis=2)).min(axis=1)
        out[k] = float(np.max(dist))
    return out


def _pair_distances(pos: FloatArray) -> FloatArray:
    """(T, N, N) vehicle distances, inf on the diagonal and for unknown positions."""
    diff = pos[:, :, None, :] - pos[:, None, :, :]
    dist = np.sqrt((diff**2).sum(axis=3))
    n = pos.shape[1]
    dist[:, np.arange(n), np.arange(n)] = np.inf
    return np.where(np.isfinite(dist), dist, np.inf)


def _entries(close: NDArray[np.bool_]) -> int:
    """Number of False → True transitions along axis 0 (an initial True counts)."""
    before = np.zeros_like(close[:1])
    return int(np.count_nonzero(close & ~np.concatenate([before, close[:-1]])))


def _pairs(traj: Trajectory, safety_radius: float) -> dict[str, Any]:
    n = traj.pos.shape[1]
    if n < 2:
        return {"min": None, "collisions": 0}
    if n <= 64:
        dist = _pair_distances(traj.pos)
        iu = np.triu_indices(n, 1)
        upper = dist[:, iu[0], iu[1]]
        return {"min": float(upper.min()), "collisions": _entries(upper < safety_radius)}
    best, collisions, prev = math.inf, 0, set[tuple[int, int]]()
    for k in range(traj.t.size):
        known = np.isfinite(traj.pos[k]).all(axis=1)
        idx = np.flatnonzero(known)
        tree = cKDTree(traj.pos[k][idx])
        d, _ = tree.query(traj.pos[k][idx], k=2)
        best = min(best, float(d[:, 1].min()))
        close = {(int(idx[a]), int(idx[b])) for a, b in tree.query_pairs(safety_radius)}
        collisions += len(close - prev)
        prev = close
    return {"min": best, "collisions": collisions}


def _obstacles(traj: Trajectory, params: ControlParams, safety_radius: float) -> dict[str, Any]:
    if not params.obstacles:
        return {"min": None, "collisions": 0}
    obs = ObstacleSet(params.obstacles)
    t_n = traj.pos.shape[:2]
    flat = np.nan_to_num(traj.pos.reshape(-1, 2), nan=1e12)
    dist, _ = obs.clearance(to_complex(flat))
    dist = dist.reshape(*t_n, -1)
    return {"min": float(dist.min()), "collisions": _entries(dist < safety_radius)}


def _leader_changes(traj: Trajectory, events: Sequence[object] | None) -> list[dict[str, Any]]:
    vehicle_ids = traj.ids.tolist()
    if events is not None:
        return [
            {
                "t": round(e.t, 3),
                "old": vehicle_ids[e.old] if e.old >= 0 else None,
                "new": vehicle_ids[e.new],
                "reason": e.reason,
            }
            for e in events
            if isinstance(e, LeaderChanged) and e.reason != "initial"
        ]
    out = []
    for k in np.flatnonzero(np.diff(traj.leader) != 0) + 1:
        old, new = int(traj.leader[k - 1]), int(traj.leader[k])
        if old >= 0 and new >= 0:
            out.append(
                {
                    "t": round(float(traj.t[k]), 3),
                    "old": vehicle_ids[old],
                    "new": vehicle_ids[new],
                    "reason": "unknown",
                }
            )
    return out


def _first_time(t: FloatArray, mask: NDArray[np.bool_]) -> float | None:
    hits = np.flatnonzero(mask)
    return None if hits.size == 0 else round(float(t[hits[0]] - t[0]), 3)


def compute_metrics(
    traj: Trajectory,
    params: ControlParams,
    safety_radius: float,
    events: Sequence[object] | None = None,
    dropped: Mapping[int, float] | None = None,
    legs: Sequence[Mapping[str, Any]] | None = None,
    route: RouteTrace | None = None,
) -> dict[str, Any]:
    """The metrics.json dictionary (plain JSON types) for one recorded run.

    The target figures (time_to_target, alpha_at_reach_deg, ...) judge the run against
    the first leg's target where it starts; ``legs`` (the controller's own records,
    :meth:`swarm_ctl.flight.legs.LegRecord.fields`) are each leg's figures against its
    target as it moved, and go under ``"legs"``.

    ``dropped`` (mission id → time it left the formation) keeps the vehicles that left
    out of the formation figures from then on; they still count for the distances."""
    members = in_formation(traj, dropped)
    err = formation_error_series(traj, params, members, route)
    alpha = alpha_series(traj, params, route)
    tol = FORMATION_TOLERANCE * params.spacing
    pairs = _pairs(traj, safety_radius)
    obstacles = _obstacles(traj, params, safety_radius)
    lead_pos = traj.pos[np.arange(traj.t.size), np.maximum(traj.leader, 0)]
    aim = np.broadcast_to(np.asarray(params.target), lead_pos.shape)
    first_leg = np.ones(traj.t.size, dtype=bool)
    if route is not None:
        aim, first_leg = route.target, route.leg == 0
    lead_dist = np.hypot(*(lead_pos - aim).T)
    at_target = (lead_dist <= params.reach_radius) & first_leg
    reach = np.flatnonzero(at_target & (traj.leader >= 0))
    alpha_reach = float(np.degrees(alpha[reach[0]])) if reach.size else None
    final_err = float(err[-1])
    return {
        "vehicles": int(traj.ids.size),
        "vehicles_in_formation": int(members[-1].sum()),
        "dropped": sorted(int(v) for v in (dropped or {}) if v in traj.ids),
        "duration": round(float(traj.t[-1] - traj.t[0]), 3),
        "formation_tolerance": tol,
        "time_to_formation": _first_time(traj.t, err <= tol),
        "final_formation_error": final_err if math.isfinite(final_err) else None,
        "min_pairwise_distance": pairs["min"],
        "min_obstacle_clearance": obstacles["min"],
        "safety_radius": safety_radius,
        "collisions": {
            "vehicle_vehicle": pairs["collisions"],
            "vehicle_obstacle": obstacles["collisions"],
            "total": pairs["collisions"] + obstacles["collisions"],
        },
        "final_alpha_deg": float(np.degrees(alpha[-1])) if np.isfinite(alpha[-1]) else None,
        "alpha_at_reach_deg": alpha_reach,
        "time_to_target": _first_time(traj.t, at_target),
        "final_leader_distance_to_target": float(lead_dist[-1]),
        "leader_changes": _leader_changes(traj, events),
        "legs": [dict(leg) for leg in legs or ()],
    }
