"""WGS-84 geodetic <-> local NED around a mission origin (flat-earth tangent plane).

Uses the meridian and prime-vertical radii of curvature at the origin: within a few km of
it the error is below a centimetre, far below GNSS accuracy.
"""

from __future__ import annotations

import math

_A = 6378137.0
_F = 1.0 / 298.257223563
_E2 = _F * (2.0 - _F)


def _radii(lat_deg: float) -> tuple[float, float]:
    s = math.sin(math.radians(lat_deg))
    w = 1.0 - _E2 * s * s
    return _A * (1.0 - _E2) / w**1.5, _A / math.sqrt(w)


def geodetic_to_ned(
    lat_deg: float, lon_deg: float, origin_lat_deg: float, origin_lon_deg: float
) -> tuple[float, float]:
    """(north, east) in metres of a point relative to the origin."""
    m, n = _radii(origin_lat_deg)
    dlon = (lon_deg - origin_lon_deg + 180.0) % 360.0 - 180.0
    north = math.radians(lat_deg - origin_lat_deg) * m
    east = math.radians(dlon) * n * math.cos(math.radians(origin_lat_deg))
    return north, east


def ned_to_geodetic(
    north: float, east: float, origin_lat_deg: float, origin_lon_deg: float
) -> tuple[float, float]:
    """(lat, lon) in degrees of a point `north`, `east` metres from the origin."""
    m, n = _radii(origin_lat_deg)
    lat = origin_lat_deg + math.degrees(north / m)
    lon = origin_lon_deg + math.degrees(east / (n * math.cos(math.radians(origin_lat_deg))))
    return lat, (lon + 180.0) % 360.0 - 180.0
