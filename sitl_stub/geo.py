"""Local metres ↔ geodetic coordinates, the way PX4 converts them.

PX4 does not use the WGS84 ellipsoid for its local frame: ``MapProjection`` in PX4's
``src/lib/geo/geo.cpp`` is the azimuthal equidistant projection on a sphere of radius
``CONSTANTS_RADIUS_OF_EARTH`` = 6 371 000 m around the EKF origin. The latitude and
longitude PX4 sends in GLOBAL_POSITION_INT and HOME_POSITION are the *reprojection* of its
local position around that origin, and a global setpoint becomes a local one by
*projection*. The stub imitates PX4, so it does the same, formula for formula, including
PX4's special case for a point at the reference (angular distance c = 0). A flat-earth
approximation (what this module used to do) differs from PX4 by 8.5 cm at 1 km east of
Zurich and 2.1 m at 5 km: the east axis of the azimuthal projection is a great circle,
not the parallel. PX4 holds local coordinates in float32 (≤ 0.25 mm rounding at 5 km);
the stub keeps float64, far below the 1e-7° (≈ 1 cm) resolution of the lat/lon fields.

The maths (Snyder, *Map Projections: A Working Manual*, USGS 1987; PX4 cites
MathWorld's "Azimuthal Equidistant Projection"): with reference φ0, λ0, the angular
distance c of a point φ, λ from the reference is

    cos c = sin φ0 sin φ + cos φ0 cos φ cos(λ − λ0)

and, with k = c / sin c (k = 1 at c = 0),

    north = R k (cos φ0 sin φ − sin φ0 cos φ cos(λ − λ0))
    east  = R k cos φ sin(λ − λ0)

The inverse, with c = √(north² + east²) / R, is

    φ = asin(cos c sin φ0 + (north/R) sin c cos φ0 / c)
    λ = λ0 + atan2((east/R) sin c, c cos φ0 cos c − (north/R) sin φ0 sin c)

Altitude is not projected: PX4's local z is minus the height above the origin's altitude.

The ground controller has its own copy of the projection (``swarm_ctl.geo``): the stub
stands in for PX4 and the controller must work against real PX4, so neither package
imports the other; a test checks that the two agree.

Conventions: mission frame x = east, y = north (metres from the mission home);
MAVLink local frame NED (x = north, y = east, z = down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS = 6_371_000.0  # m, PX4's CONSTANTS_RADIUS_OF_EARTH (a sphere, not WGS84)


def project(lat0: float, lon0: float, lat: float, lon: float) -> tuple[float, float]:
    """North, east in metres of ``lat``/``lon`` from the reference ``lat0``/``lon0`` (deg).

    PX4's ``MapProjection::project`` (which returns float32; this keeps float64).
    """
    ref_lat = math.radians(lat0)
    ref_sin, ref_cos = math.sin(ref_lat), math.cos(ref_lat)
    lat_rad = math.radians(lat)
    sin_lat, cos_lat = math.sin(lat_rad), math.cos(lat_rad)
    d_lon = math.radians(lon) - math.radians(lon0)
    cos_d_lon = math.cos(d_lon)
    cos_c = min(1.0, max(-1.0, ref_sin * sin_lat + ref_cos * cos_lat * cos_d_lon))
    c = math.acos(cos_c)
    k = c / math.sin(c) if c != 0.0 else 1.0  # at the reference itself: no scale
    north = k * (ref_cos * sin_lat - ref_sin * cos_lat * cos_d_lon) * EARTH_RADIUS
    east = k * cos_lat * math.sin(d_lon) * EARTH_RADIUS
    return north, east


def reproject(lat0: float, lon0: float, north: float, east: float) -> tuple[float, float]:
    """Latitude, longitude (deg) of the point ``north``/``east`` metres from the reference.

    PX4's ``MapProjection::reproject``. Longitude is not wrapped (PX4 does not wrap it).
    """
    x_rad = north / EARTH_RADIUS
    y_rad = east / EARTH_RADIUS
    c = math.sqrt(x_rad * x_rad + y_rad * y_rad)
    if c == 0.0:
        return lat0, lon0  # the reference itself (the general formula divides by c)
    ref_lat = math.radians(lat0)
    ref_sin, ref_cos = math.sin(ref_lat), math.cos(ref_lat)
    sin_c, cos_c = math.sin(c), math.cos(c)
    arg = min(1.0, max(-1.0, cos_c * ref_sin + x_rad * sin_c * ref_cos / c))
    lat_rad = math.asin(arg)
    lon_rad = math.radians(lon0) + math.atan2(
        y_rad * sin_c, c * ref_cos * cos_c - x_rad * ref_sin * sin_c
    )
    return math.degrees(lat_rad), math.degrees(lon_rad)


@dataclass(frozen=True)
class GeoPoint:
    """Latitude and longitude in degrees, altitude AMSL in metres."""

    lat: float
    lon: float
    alt: float

    def offset(self, north: float, east: float, up: float = 0.0) -> GeoPoint:
        """The point ``north``/``east``/``up`` metres from this one, as PX4 reports it.

        This is PX4's reprojection around this point (its EKF origin), see the module doc.
        """
        lat, lon = reproject(self.lat, self.lon, north, east)
        return GeoPoint(lat, lon, self.alt + up)

    def ned_to(self, other: GeoPoint) -> tuple[float, float, float]:
        """NED vector in metres from this point to ``other`` (inverse of offset).

        PX4's projection around this point.
        """
        north, east = project(self.lat, self.lon, other.lat, other.lon)
        return north, east, self.alt - other.alt


def parse_home(text: str) -> GeoPoint:
    """``LAT,LON,ALT`` as given on the command line."""
    parts = [float(p) for p in text.split(",")]
    if len(parts) != 3:
        raise ValueError(f"--home wants LAT,LON,ALT, got {text!r}")
    return GeoPoint(*parts)


PX4_DEFAULT_HOME = GeoPoint(47.397742, 8.545594, 488.0)
