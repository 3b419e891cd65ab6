"""Build the frame and bounds a configuration describes."""

from __future__ import annotations

import numpy as np

from .bounds import Bounds, Geofence, Limits
from .comms import InProcessMedium, Medium, link_model
from .config import Config
from .errors import ConfigError
from .frames import Frame
from .types import Geodetic


def frame_of(cfg: Config) -> Frame:
    """Local ENU about the configured origin (altitude AMSL, with its geoid separation)."""
    o = cfg.world.origin
    return Frame(Geodetic(o.lat_deg, o.lon_deg, o.alt_m), o.geoid_separation_m)


def bounds_of(cfg: Config, frame: Frame) -> Bounds:
    w = cfg.world
    lim = Limits(w.limits.max_speed_m_s, w.limits.max_vertical_speed_m_s, w.limits.clip)
    fence = None
    if w.geofence is not None:
        g = w.geofence
        try:
            if g.frame == "geodetic":
                fence = Geofence.from_geodetic(frame, g.polygon, g.altitude_min_m, g.altitude_max_m)
            else:
                fence = Geofence(tuple(tuple(p) for p in g.polygon), g.altitude_min_m, g.altitude_max_m)
        except ValueError as exc:  # a configuration built without validation
            raise ConfigError("world.geofence", str(exc)) from None
    return Bounds(lim, fence)


def medium_of(cfg: Config, swarm, rng: np.random.Generator, on_contact=None) -> Medium:
    """The radio medium with a radio for every ground node and vehicle (vehicles hear at their live position).

    Its delivery stream is drawn from the run's generator here, once; observations never draw from it."""
    c = cfg.world.comms
    link = link_model(c.model, c.range_m, horizontal=c.horizontal, path_loss_exponent=c.path_loss_exponent,
                      sigma_db=c.sigma_db)
    medium = InProcessMedium(link, np.random.default_rng(rng.integers(2**63)), c.association_delay_s,
                             c.ground_to_ground, on_contact)
    for node in cfg.ground_nodes:
        pos = tuple(node.position)
        medium.attach(node.id, lambda p=pos: p, ground=True)
    for v in swarm:
        medium.attach(v.id, lambda v=v: v.position)
    return medium
