"""Local metres ↔ geodetic coordinates.

Flat-earth (equirectangular) projection about a reference point: good to millimetres over
the few kilometres a swarm mission spans, and exactly invertible, which matters because the
controller places vehicles in a shared frame from GLOBAL_POSITION_INT.

Conventions: mission frame x = east, y = north (metres from the mission home);
MAVLink local frame NED (x = north, y = east, z = down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS = 6_371_000.0  # m, mean radius


@dataclass(frozen=True)
class GeoPoint:
    """Latitude and longitude in degrees, altitude AMSL in metres."""

    lat: float
    lon: float
    alt: float

    def offset(self, north: float, east: float, up: float = 0.0) -> GeoPoint:
        """The point ``north``/``east``/``up`` metres from this one."""
        dlat = math.degrees(north / EARTH_RADIUS)
        dlon = math.degrees(east / (EARTH_RADIUS * math.cos(math.radians(self.lat))))
        return GeoPoint(self.lat + dlat, self.lon + dlon, self.alt + up)

    def ned_to(self, other: GeoPoint) -> tuple[float, float, float]:
        """NED vector in metres from this point to ``other`` (inverse of offset)."""
        north = math.radians(other.lat - self.lat) * EARTH_RADIUS
        east = math.radians(other.lon - self.lon) * EARTH_RADIUS * math.cos(math.radians(self.lat))
        return north, east, self.alt - other.alt


def parse_home(text: str) -> GeoPoint:
    """``LAT,LON,ALT`` as given on the command line."""
    parts = [float(p) for p in text.split(",")]
    if len(parts) != 3:
        raise ValueError(f"--home wants LAT,LON,ALT, got {text!r}")
    return GeoPoint(*parts)


PX4_DEFAULT_HOME = GeoPoint(47.397742, 8.545594, 488.0)
