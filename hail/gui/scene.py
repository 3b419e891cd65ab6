"""What the page's map and header show that does not change during a run: the geofence, the
ground nodes, the vehicles, the drivers and the configuration's name. A plain JSON dict, written
next to the run log too (``scene.json``) so a replay shows the same map."""

from __future__ import annotations

import json
import math
from pathlib import Path

SCENE_FILE = "scene.json"


def _finite_or_none(x: float) -> float | None:
    return x if math.isfinite(x) else None


def scene_of(run, config_name: str = "") -> dict:
    """The scene of a ``Run`` (from ``hail.assembly.build_run``)."""
    cfg, fence = run.config, run.bounds.geofence
    return {
        "config": config_name,
        "algorithm": cfg.algorithm.name,
        "drivers": sorted({cfg.driver_of(v) for v in cfg.vehicles}),
        "vehicles": [v.id for v in cfg.vehicles],
        "duration_s": cfg.run.duration_s,
        "geofence": None if fence is None else {
            "polygon": [list(p) for p in fence.polygon],
            "altitude_min_m": _finite_or_none(fence.altitude_min_m),
            "altitude_max_m": _finite_or_none(fence.altitude_max_m)},
        "ground_nodes": [{"id": n.id, "position": list(n.position)} for n in cfg.ground_nodes],
        "max_speed_m_s": _finite_or_none(run.bounds.limits.max_speed_m_s),
        "comms_range_m": getattr(cfg.world.comms, "range_m", None),
    }


def write_scene(folder: str | Path, scene: dict) -> None:
    (Path(folder) / SCENE_FILE).write_text(json.dumps(scene, indent=1) + "\n")


def read_scene(folder: str | Path) -> dict | None:
    path = Path(folder) / SCENE_FILE
    return json.loads(path.read_text()) if path.exists() else None
