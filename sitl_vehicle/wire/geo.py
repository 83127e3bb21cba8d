"""Local NED position to latitude/longitude around a home point (pure math, no I/O).

The projection is the azimuthal equidistant one that PX4 uses for its local frame
(``map_projection_reproject`` in PX4's ``geo`` library): a point at NED (n, e) lies at
great-circle distance sqrt(n^2 + e^2) from home along the bearing atan2(e, n), on a sphere of
radius EARTH_RADIUS_M.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Spherical Earth radius used by PX4's local projection (m), CONSTANTS_RADIUS_OF_EARTH.
EARTH_RADIUS_M = 6371000.0


@dataclass(frozen=True)
class GeoPoint:
    """A geodetic point: latitude and longitude in degrees (WGS-84), altitude in metres AMSL."""

    lat_deg: float
    lon_deg: float
    alt_m: float


class LocalProjection:
    """Maps NED metres around ``origin`` (the local frame's (0, 0, 0)) to latitude/longitude."""

    def __init__(self, origin: GeoPoint) -> None:
        self.origin = origin
        self._lat0 = math.radians(origin.lat_deg)
        self._lon0 = math.radians(origin.lon_deg)
        self._sin_lat0 = math.sin(self._lat0)
        self._cos_lat0 = math.cos(self._lat0)

    def lat_lon_deg(self, north_m: float, east_m: float) -> tuple[float, float]:
        """Latitude and longitude (degrees) of the point ``north_m``, ``east_m`` from the origin."""
        x = north_m / EARTH_RADIUS_M
        y = east_m / EARTH_RADIUS_M
        c = math.sqrt(x * x + y * y)
        if c == 0.0:
            return self.origin.lat_deg, self.origin.lon_deg
        sin_c = math.sin(c)
        cos_c = math.cos(c)
        lat = math.asin(cos_c * self._sin_lat0 + x * sin_c * self._cos_lat0 / c)
        lon = self._lon0 + math.atan2(y * sin_c, c * self._cos_lat0 * cos_c - x * self._sin_lat0 * sin_c)
        return math.degrees(lat), math.degrees(lon)

    def alt_amsl_m(self, down_m: float) -> float:
        """Altitude above mean sea level (m) of a point ``down_m`` below the origin (NED z)."""
        return self.origin.alt_m - down_m
