"""Geodetic ↔ local metres with the projection PX4 itself uses.

PX4 converts its local NED frame to and from latitude/longitude with the azimuthal
equidistant projection on a sphere around its EKF origin (``MapProjection`` in PX4's
``src/lib/geo/geo.cpp``); this module undoes exactly that, and moves each vehicle's local
positions into the mission's projection. The derivations, and how exact each step is,
are in ``docs/frames.md``. North/east in metres; mission frame x = east, y = north.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

FloatArray = np.ndarray[Any, np.dtype[np.float64]]

EARTH_RADIUS = 6_371_000.0  # m, PX4's CONSTANTS_RADIUS_OF_EARTH (a sphere, not WGS84)
_TINY = 1e-300  # a normal double: x / max(x, _TINY) = 1 for x > 0, 0 at x = 0


@dataclass(frozen=True)
class MapProjection:
    """PX4's azimuthal equidistant projection around ``lat0``/``lon0`` (degrees)."""

    lat0: float
    lon0: float
    _sin0: float = field(init=False, repr=False, compare=False)
    _cos0: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        phi0 = math.radians(self.lat0)
        object.__setattr__(self, "_sin0", math.sin(phi0))
        object.__setattr__(self, "_cos0", math.cos(phi0))

    def project(self, lat: float, lon: float) -> tuple[float, float]:
        """North, east in metres of ``lat``/``lon`` (degrees) from the reference."""
        phi = math.radians(lat)
        d_lon = math.radians(lon - self.lon0)
        sin_phi, cos_phi = math.sin(phi), math.cos(phi)
        # sin c cos α = cos φ0 sin φ − sin φ0 cos φ cos Δλ, rewritten so that it does not
        # subtract two nearly equal numbers for nearby points
        s = math.sin(0.5 * d_lon)
        n = math.sin(phi - math.radians(self.lat0)) + 2.0 * self._sin0 * cos_phi * s * s
        e = cos_phi * math.sin(d_lon)  # sin c sin α
        cos_c = self._sin0 * sin_phi + self._cos0 * cos_phi * math.cos(d_lon)
        sin_c = math.hypot(n, e)
        c = math.atan2(sin_c, cos_c)
        # k = c / sin c: → 1 at the reference (the series is exact in double precision
        # there); undefined at the antipode, where every azimuth is the same point
        k = (c / sin_c if sin_c > 0.0 else math.nan) if c >= 1e-6 else 1.0 + c * c / 6.0
        return EARTH_RADIUS * k * n, EARTH_RADIUS * k * e

    def reproject(self, north: float, east: float) -> tuple[float, float]:
        """Latitude, longitude (degrees, longitude in [-180, 180)) of a local point."""
        distance = math.hypot(north, east)
        if distance == 0.0:
            return self.lat0, self.lon0
        if not math.isfinite(distance):  # finite coordinates whose distance overflows
            return math.nan, math.nan
        c = distance / EARTH_RADIUS  # angular distance, and α the azimuth:
        cos_a, sin_a = north / distance, east / distance
        sin_c, cos_c = math.sin(c), math.cos(c)
        # The point is the unit vector cos c·r0 + sin c·(cos α·north0 + sin α·east0) where
        # r0, north0, east0 are the reference's radial, north and east unit vectors; in
        # Earth axes (x to the reference meridian on the equator, y east, z to the pole):
        x = self._cos0 * cos_c - self._sin0 * sin_c * cos_a
        y = sin_c * sin_a
        z = self._sin0 * cos_c + self._cos0 * sin_c * cos_a
        lat = math.degrees(math.atan2(z, math.hypot(x, y)))
        lon = (self.lon0 + math.degrees(math.atan2(y, x)) + 180.0) % 360.0 - 180.0
        return lat, lon

    def frame(self, lat: float, lon: float) -> FloatArray:
        """(3, 3) change of basis M from the (up, north, east) basis at ``lat``/``lon`` to
        this projection's: components ``u`` there are ``M @ u`` here. Computed once per
        origin, so that :func:`to_reference` needs no trigonometry of the origins."""
        phi = math.radians(lat)
        d_lon = math.radians(lon - self.lon0)
        sp, cp = math.sin(phi), math.cos(phi)
        sl, cl = math.sin(d_lon), math.cos(d_lon)
        s0, c0 = self._sin0, self._cos0
        # the other centre's basis in Earth axes (x to this reference's meridian)
        up = (cp * cl, cp * sl, sp)
        north = (-sp * cl, -sp * sl, cp)
        east = (-sl, cl, 0.0)
        # this reference's basis: up0 = (c0, 0, s0), north0 = (-s0, 0, c0), east0 = (0, 1, 0)
        return np.array(
            [
                [c0 * v[0] + s0 * v[2] for v in (up, north, east)],
                [-s0 * v[0] + c0 * v[2] for v in (up, north, east)],
                [v[1] for v in (up, north, east)],
            ]
        )


def to_reference(
    frames: FloatArray, north: FloatArray, east: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """North, east in the reference projection of local positions in each vehicle's own.

    ``frames`` (3, 3, N) stacks :meth:`MapProjection.frame` of every vehicle's origin;
    ``north``/``east`` (N,) are PX4's LOCAL_POSITION_NED x, y. The result is
    ``reference.project(origin_i.reproject(north_i, east_i))``, vectorised, NaN where
    origin or position is unknown (derivation: ``docs/frames.md``).
    """
    d = np.hypot(north, east)
    c = d * (1.0 / EARTH_RADIUS)
    # sin c·cos α = sin(c)/d · north (the max only keeps d = 0 from dividing by zero:
    # sin 0 = 0 there and so is north; NaN still propagates)
    k = np.sin(c) / np.maximum(d, _TINY)
    v = frames[:, 0] * np.cos(c) + frames[:, 1] * (k * north) + frames[:, 2] * (k * east)
    t = np.hypot(v[1], v[2])  # sin c'
    # R·c'/sin c' (→ R at the reference itself: atan2(tiny, ~1) / tiny = 1)
    scale = np.arctan2(t, v[0]) / np.maximum(t, _TINY) * EARTH_RADIUS
    return scale * v[1], scale * v[2]


def origin_from_home(
    home_lat: float, home_lon: float, home_north: float, home_east: float
) -> tuple[float, float]:
    """Latitude, longitude of the EKF origin O that PX4's HOME_POSITION implies.

    HOME_POSITION gives the home's geodetic position and its local position
    (home_north, home_east) around O, which is all a vehicle that does not send
    GPS_GLOBAL_ORIGIN tells of its frame. Closed form, derived in ``docs/frames.md``.
    """
    distance = math.hypot(home_north, home_east)
    if distance == 0.0:
        return home_lat, home_lon  # home at the origin
    if not math.isfinite(distance):
        return math.nan, math.nan  # PX4 sends NaN x/y while its local position is invalid
    c = distance / EARTH_RADIUS
    cos_b, sin_b = home_north / distance, home_east / distance
    sin_c, cos_c = math.sin(c), math.cos(c)
    a, b = cos_c, sin_c * cos_b
    ratio = math.sin(math.radians(home_lat)) / math.hypot(a, b)
    phi = math.asin(min(1.0, max(-1.0, ratio))) - math.atan2(b, a)
    d_lon = math.atan2(sin_c * sin_b, cos_c * math.cos(phi) - b * math.sin(phi))
    lon = (home_lon - math.degrees(d_lon) + 180.0) % 360.0 - 180.0
    return math.degrees(phi), lon
