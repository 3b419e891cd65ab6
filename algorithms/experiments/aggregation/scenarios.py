"""The run configuration of one aggregation run on a W x L rectangle (a plain mapping for
``hail.parse_config``), and the per-run secret.

The schedule's secret never enters the configuration: ``run_config`` puts it in the environment variable
``RUN_SECRET_ENV`` of the process that runs it (a worker, or this process), which the configuration names.
"""

from __future__ import annotations

import hashlib
import hmac
import os

RUN_SECRET_ENV = "HAIL_AGGREGATION_RUN_SECRET"
CYCLES_PER_RUN = 5  # from any first edge: two long and two short cycles, and a long-short-long dissemination


def rectangle(width_m: float, length_m: float) -> list[tuple[float, float]]:
    """User nodes on the corners, counter-clockwise from the origin: edges 0 and 2 are ``width_m`` long."""
    return [(0.0, 0.0), (width_m, 0.0), (width_m, length_m), (0.0, length_m)]


def run_secret(base: bytes, seed: int) -> str:
    """Run ``seed``'s secret, from the sweep's base secret (hex text, 256 bits)."""
    return hmac.new(base, b"hail.aggregation.run/1" + seed.to_bytes(8, "big"), hashlib.sha256).hexdigest()


def scenario_config(*, size_m, altitude_m: float, seed: int, params: dict | None = None,
                    cycles: int = CYCLES_PER_RUN, duration_s: float = 600.0, driver: str = "sim",
                    secret_env: str = RUN_SECRET_ENV) -> dict:
    """Four vehicles starting airborne at the vertices (``altitude_m`` above the corners)."""
    width_m, length_m = float(size_m[0]), float(size_m[1])
    corners = rectangle(width_m, length_m)
    half = max(width_m, length_m) / 2
    margin_m = 0.5 * half + 0.5  # the ellipsoid reaches b r = half the half-edge across an edge
    band_m = 0.2 * half + 0.5  # and c r above and below
    p = {"altitude_m": altitude_m, "rendezvous": cycles, "secret_env": secret_env, **(params or {})}
    speed = p.get("max_speed_m_s", 2.0)
    exchange = p.get("exchange_range_m", 0.35)
    return {
        "world": {
            "geofence": {"polygon": [[-margin_m, -margin_m], [width_m + margin_m, -margin_m],
                                     [width_m + margin_m, length_m + margin_m], [-margin_m, length_m + margin_m]],
                         "altitude_min_m": max(0.05, altitude_m - band_m), "altitude_max_m": altitude_m + band_m},
            "limits": {"max_speed_m_s": speed, "max_vertical_speed_m_s": p.get("max_vertical_speed_m_s", 1.0)},
            "comms": {"model": "disk", "range_m": exchange + 0.15, "horizontal": False},
        },
        "defaults": {"driver": driver},
        "vehicles": [{"id": f"uav{i + 1}", "start": [x, y, altitude_m]} for i, (x, y) in enumerate(corners)],
        "ground_nodes": [{"id": f"user{i + 1}", "position": [x, y, 0.0]} for i, (x, y) in enumerate(corners)],
        "algorithm": {"name": "aggregation", "params": p},
        "run": {"duration_s": duration_s, "seed": seed, "progress": False,
                "launch": {"altitude_m": altitude_m, "separation_m": 0.0}},
    }


def run_config(*, secret: str, **kwargs) -> dict:
    """``scenario_config`` for this process, its secret set in the environment it names."""
    cfg = scenario_config(**kwargs)
    os.environ[cfg["algorithm"]["params"]["secret_env"]] = secret
    return cfg
