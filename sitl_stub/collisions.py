"""Ground truth: collisions between vehicles and with mission obstacles.

Positions are compared in the mission frame, through :class:`~sitl_stub.geo.MissionFrame`
(the vehicles' local frames are not parallel). A pair of vehicles collides while its 3-D
distance is below the safety radius; a vehicle and an obstacle (a column or wall of
unlimited height) while their horizontal distance is. Each contact is recorded once, from
start to end, with the closest distance reached. Beside the contacts, the closest two
vehicles ever came while both were airborne (above :data:`AIRBORNE_UP`), so a report
says how near a flight came to a contact, not only whether it had one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .geo import MissionFrame
from .mission_file import Circle, Obstacle, Polyline

BRUTE_FORCE_MAX = 256

#: Height (m, mission frame) above which a vehicle counts as airborne for the closest
#: pair: vehicles parked side by side before take-off are no near miss.
AIRBORNE_UP = 1.0


@dataclass
class Contact:
    """One collision: vehicles a and b (system ids) or vehicle a and obstacle b (index)."""

    kind: str
    a: int
    b: int
    t_start: float
    min_distance: float
    t_end: float | None = None

    def as_dict(self) -> dict[str, object]:
        return {
            "kind": self.kind,
            "a": self.a,
            "b": self.b,
            "t_start": round(self.t_start, 3),
            "t_end": None if self.t_end is None else round(self.t_end, 3),
            "min_distance": round(self.min_distance, 3),
        }


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def obstacle_distance(obstacle: Obstacle, xy: np.ndarray) -> np.ndarray:
    """Horizontal distance of each point to the obstacle (0 inside a circle)."""
    if isinstance(obstacle, Circle):
        d = np.linalg.norm(xy - np.asarray(obstacle.center), axis=1) - obstacle.radius
        return np.maximum(d, 0.0)
    assert isinstance(obstacle, Polyline)
    pts = np.asarray(obstacle.points, dtype=float)
    if len(pts) == 1:
        return np.linalg.norm(xy - pts[0], axis=1)
    return np.min([_segment_distance(xy, pts[k], pts[k + 1]) for k in range(len(pts) - 1)], axis=0)


class CollisionMonitor:
    """Tracks contacts as the fleet moves."""

    def __init__(
        self,
        sysids: list[int],
        safety_radius: float,
        obstacles: tuple[Obstacle, ...],
        frame: MissionFrame,
    ) -> None:
        """``frame`` places each vehicle's local frame in the mission frame."""
        self.sysids = sysids
        self.frame = frame
        self.radius = safety_radius
        self.obstacles = obstacles
        self.active: dict[tuple[str, int, int], Contact] = {}
        self.contacts: list[Contact] = []
        #: The closest airborne pair so far: (distance, sysid a, sysid b, time).
        self.closest: tuple[float, int, int, float] | None = None

    def closest_dict(self) -> dict[str, object] | None:
        """The closest airborne pair, for the report (None: never two in the air)."""
        if self.closest is None:
            return None
        distance, a, b, t = self.closest
        return {"a": a, "b": b, "t": round(t, 3), "distance": round(distance, 3)}

    def _update_closest(self, now: float, positions: np.ndarray) -> None:
        """Each airborne vehicle's nearest airborne neighbour; keep the closest ever."""
        up = np.flatnonzero(positions[:, 2] > AIRBORNE_UP)
        if up.size < 2:
            return
        distance, nearest = cKDTree(positions[up]).query(positions[up], k=2)
        k = int(np.argmin(distance[:, 1]))
        best = float(distance[k, 1])
        if self.closest is None or best < self.closest[0]:
            a, b = sorted((self.sysids[up[k]], self.sysids[up[nearest[k, 1]]]))
            self.closest = (best, a, b, now)

    def world(self, local_ned: np.ndarray) -> np.ndarray:
        """Mission-frame (east, north, up) of local NED positions (N, 3)."""
        return self.frame.to_mission(np.asarray(local_ned, dtype=float).reshape(-1, 3))

    def _pairs(self, positions: np.ndarray) -> list[tuple[int, int, float]]:
        """Vehicle index pairs closer than the radius, with their distance."""
        count = len(positions)
        if count < 2:
            return []
        if count <= BRUTE_FORCE_MAX:
            gaps = positions[:, None, :] - positions[None, :, :]
            distance = np.linalg.norm(gaps, axis=2)
            first, second = np.nonzero(np.triu(distance < self.radius, k=1))
            return [
                (int(a), int(b), float(distance[a, b])) for a, b in zip(first, second, strict=True)
            ]
        pairs = cKDTree(positions).query_pairs(self.radius, output_type="ndarray")
        return [
            (int(a), int(b), float(np.linalg.norm(positions[a] - positions[b]))) for a, b in pairs
        ]

    def check(self, now: float, local_ned: np.ndarray) -> None:
        """Update contacts for the positions at time ``now``."""
        positions = self.world(local_ned)
        self._update_closest(now, positions)
        seen: dict[tuple[str, int, int], float] = {}
        for a, b, distance in self._pairs(positions):
            seen[("vehicle", self.sysids[a], self.sysids[b])] = distance
        for index, obstacle in enumerate(self.obstacles):
            distances = obstacle_distance(obstacle, positions[:, :2])
            for a in np.flatnonzero(distances < self.radius).tolist():
                seen[("obstacle", self.sysids[a], index)] = float(distances[a])
        for key, distance in seen.items():
            contact = self.active.get(key)
            if contact is None:
                contact = Contact(key[0], key[1], key[2], now, distance)
                self.active[key] = contact
                self.contacts.append(contact)
            contact.min_distance = min(contact.min_distance, distance)
        for key in [key for key in self.active if key not in seen]:
            self.active.pop(key).t_end = now
