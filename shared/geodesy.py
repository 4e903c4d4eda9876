"""Local NED metres <-> WGS84 around a home point (flat-earth; fine over a survey's extent)."""

from __future__ import annotations

import math

__all__ = ["EARTH_RADIUS_M", "ned_to_global", "global_to_ned", "origin_from_fix"]

EARTH_RADIUS_M = 6378137.0


def ned_to_global(n: float, e: float, d: float, lat0: float, lon0: float, alt0: float) -> tuple[float, float, float]:
    lat = lat0 + math.degrees(n / EARTH_RADIUS_M)
    lon = lon0 + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    return lat, lon, alt0 - d


def global_to_ned(lat: float, lon: float, alt: float, lat0: float, lon0: float, alt0: float) -> tuple[float, float, float]:
    n = math.radians(lat - lat0) * EARTH_RADIUS_M
    e = math.radians(lon - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    return n, e, alt0 - alt


def origin_from_fix(n: float, e: float, d: float, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
    """The (lat, lon, alt) of the local frame's origin, from one point known in both frames
    (the vehicle's local NED position and its global position at the same moment): the exact
    inverse of :func:`ned_to_global` in ``lat0, lon0, alt0``."""
    lat0 = lat - math.degrees(n / EARTH_RADIUS_M)
    lon0 = lon - math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    return lat0, lon0, alt + d
