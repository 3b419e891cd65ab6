"""Build the frame and bounds a configuration describes."""

from __future__ import annotations

from .bounds import Bounds, Geofence, Limits
from .config import Config
from .frames import Frame
from .types import Geodetic


def frame_of(cfg: Config) -> Frame:
    o = cfg.world.origin
    return Frame(Geodetic(o.lat_deg, o.lon_deg, o.alt_m))


def bounds_of(cfg: Config, frame: Frame) -> Bounds:
    w = cfg.world
    lim = Limits(w.limits.max_speed_m_s, w.limits.max_vertical_speed_m_s, w.limits.clip)
    fence = None
    if w.geofence is not None:
        g = w.geofence
        if g.frame == "geodetic":
            fence = Geofence.from_geodetic(frame, g.polygon, g.altitude_min_m, g.altitude_max_m)
        else:
            fence = Geofence(tuple(tuple(p) for p in g.polygon), g.altitude_min_m, g.altitude_max_m)
    return Bounds(lim, fence)
