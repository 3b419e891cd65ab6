"""Build the run configuration of one ferrying experiment (a plain mapping for ``hail.parse_config``)."""

from __future__ import annotations

import numpy as np

from hail import geometry
from hail.seeding import generator
from hail_algorithms.stigmergy.analysis import edge_lengths

from .profiles import profile as get_profile


def route_problem(polygon) -> str | None:
    """None when the users can be the vertices of the route: a convex polygon in traversal order (the
    predictions and the ferries' rule for their first user assume it); else what is wrong with it."""
    problem = geometry.polygon_problem(polygon)
    if problem is None and not geometry.is_convex(polygon):
        problem = "is not convex (the users must be the vertices of a convex polygon, in traversal order)"
    return problem


def square(side: float) -> list[tuple[float, float]]:
    """Users on the corners of a square, traversed counter-clockwise from the origin corner."""
    return [(0.0, 0.0), (side, 0.0), (side, side), (0.0, side)]


def point_at(polygon, arc: float) -> tuple[float, float]:
    """The point at arc length ``arc`` along the route from user 0."""
    edges = edge_lengths(polygon)
    arc %= sum(edges)
    for i, e in enumerate(edges):
        if arc <= e or i == len(edges) - 1:
            a, b = polygon[i], polygon[(i + 1) % len(polygon)]
            f = min(1.0, arc / e) if e else 0.0
            return (a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]))
        arc -= e
    raise AssertionError("unreachable")


def start_arcs(polygon, ferries: int, rng: np.random.Generator, start: str, near_m: float) -> list[float]:
    """Initial route positions: ``perimeter`` uniform at random along the route; ``near_user``
    at random within ``near_m`` before user 0 (the paper's emulation start)."""
    perimeter = sum(edge_lengths(polygon))
    if start == "perimeter":
        return [float(a) for a in rng.uniform(0, perimeter, ferries)]
    if start == "near_user":
        return [float(perimeter - a) for a in rng.uniform(0, near_m, ferries)]
    raise ValueError(f"unknown start '{start}' (perimeter or near_user)")


def scenario_config(*, polygon, ferries: int, s_min: float, s_max: float, decay_s: float, duration_s: float,
                    seed: int, profile: str = "ideal", contact_range_m: float | None = None,
                    start: str = "perimeter", near_m: float | None = None, packet_period_s: float = 1.0,
                    altitude_m: float = 2.0, layer_m: float = 1.0, initial_speeds: list[float] | None = None,
                    driver: str = "sim") -> dict:
    """Ferries on the simulator (starting airborne, layered in altitude), users at the polygon's vertices."""
    problem = route_problem(polygon)
    if problem:
        raise ValueError(f"polygon {problem}")
    polygon = [(float(x), float(y)) for x, y in polygon]
    perimeter = sum(edge_lengths(polygon))
    rng = generator(seed)  # np.random.default_rng(seed)'s stream
    contact = contact_range_m if contact_range_m is not None else perimeter * 1e-6
    arcs = start_arcs(polygon, ferries, rng, start, near_m if near_m is not None else 2 * contact)
    prof = get_profile(profile)
    xs, ys = [p[0] for p in polygon], [p[1] for p in polygon]
    margin = 0.05 * perimeter
    fence = [[min(xs) - margin, min(ys) - margin], [max(xs) + margin, min(ys) - margin],
             [max(xs) + margin, max(ys) + margin], [min(xs) - margin, max(ys) + margin]]
    vehicles = []
    for k, arc in enumerate(arcs):
        x, y = point_at(polygon, arc)
        vehicles.append({"id": f"ferry{k + 1}", "start": [x, y, altitude_m + layer_m * (ferries - 1 - k)]})
    params = {"s_min": s_min, "s_max": s_max, "decay_s": decay_s, "packet_period_s": packet_period_s}
    if initial_speeds is not None:
        params["initial_speeds"] = list(initial_speeds)
    return {
        "world": {
            "geofence": {"polygon": fence, "altitude_min_m": -1.0, "altitude_max_m": altitude_m + layer_m * ferries + 1},
            "limits": {"max_speed_m_s": s_max},
            "comms": {"model": "disk", "range_m": contact, **prof.comms()},
        },
        "defaults": {"driver": driver, "options": prof.sim_options() if driver == "sim" else {}},
        "vehicles": vehicles,
        "ground_nodes": [{"id": f"user{i + 1}", "position": [x, y, 0.0]} for i, (x, y) in enumerate(polygon)],
        "algorithm": {"name": "stigmergy", "params": params},
        "run": {"duration_s": duration_s, "seed": seed, "progress": False,
                "launch": {"altitude_m": altitude_m, "separation_m": layer_m}},
    }
