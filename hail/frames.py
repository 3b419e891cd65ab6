"""The canonical frame: local ENU metres about a geodetic origin (WGS84).

Drivers convert their vehicle's native frames into it: PX4 reports NED and
WGS84, a Crazyflie its local mocap frame. Geodesy is delegated to pymap3d.

Altitudes in the SDK are metres above mean sea level (AMSL), as autopilots,
ground stations and maps give them; pymap3d works with heights above the WGS84
ellipsoid. The frame converts between the two here and nowhere else, with one
geoid separation N for the whole area (h = AMSL + N; N varies by well under a
metre over a few kilometres).
"""

from __future__ import annotations

from dataclasses import dataclass

import pymap3d

from .types import Geodetic, Vec3


@dataclass(frozen=True)
class Frame:
    """Local ENU about ``origin``; ``origin.alt_m`` (AMSL) is the altitude of z = 0.

    ``geoid_separation_m`` is N at the origin: the ellipsoid height minus the AMSL altitude
    (between about -107 m and +85 m on Earth; 0 treats AMSL as ellipsoid height).
    """

    origin: Geodetic
    geoid_separation_m: float = 0.0

    def to_enu(self, point: Geodetic) -> Vec3:
        o, n_m = self.origin, self.geoid_separation_m
        e, n, u = pymap3d.geodetic2enu(point[0], point[1], point[2] + n_m, o.lat_deg, o.lon_deg, o.alt_m + n_m)
        return Vec3(float(e), float(n), float(u))

    def to_geodetic(self, position: Vec3) -> Geodetic:
        o, n_m = self.origin, self.geoid_separation_m
        lat, lon, h = pymap3d.enu2geodetic(position[0], position[1], position[2], o.lat_deg, o.lon_deg,
                                           o.alt_m + n_m)
        return Geodetic(float(lat), float(lon), float(h) - n_m)


def ned_to_enu(v) -> Vec3:
    """North-east-down to east-north-up (same origin)."""
    return Vec3(v[1], v[0], -v[2])


def enu_to_ned(v) -> tuple[float, float, float]:
    return (v[1], v[0], -v[2])


def yaw_ned_to_enu_deg(yaw_ned_deg: float) -> float:
    """NED heading (0 = north, clockwise) to ENU yaw (0 = east, counter-clockwise), in [-180, 180)."""
    return ((90.0 - yaw_ned_deg) + 180.0) % 360.0 - 180.0
