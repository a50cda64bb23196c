"""Geodetic ↔ local metres with the projection PX4 itself uses.

PX4 keeps its position in a local NED frame and converts to and from latitude/longitude
with the azimuthal equidistant projection on a *sphere* of radius 6 371 000 m around its
EKF origin (``MapProjection`` in PX4's ``src/lib/geo/geo.cpp``). Every lat/lon it sends
(GLOBAL_POSITION_INT, HOME_POSITION) is that reprojection of its local position. To put
vehicles into the mission frame the ground station must undo exactly that, so it projects
their lat/lon around the mission home with the same spherical projection. An ENU
conversion on the WGS84 ellipsoid (what this package used before, via pymap3d) disagrees
with PX4 by about 0.3 % east–west at Zurich's latitude (3.0 m at 1 km east, 15 m at
5 km) and 0.007 % north–south, and it also drops the height by the Earth's curvature
(8 cm at 1 km), whereas PX4's local z is plain altitude difference.

The maths (Snyder, *Map Projections: A Working Manual*, USGS 1987): a point
at angular distance c and azimuth α from the reference φ0, λ0 maps to
north = R c cos α, east = R c sin α. This module evaluates it in a form that is well
conditioned at short range (c from atan2, the north numerator without cancellation),
so it agrees with PX4's acos-based formulas to nanometres while not sharing their code;
``sitl_stub.geo`` holds the PX4-faithful version, and a test checks one against the other.

Conventions: north/east in metres; mission frame x = east, y = north.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

EARTH_RADIUS = 6_371_000.0  # m, PX4's CONSTANTS_RADIUS_OF_EARTH (a sphere, not WGS84)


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
