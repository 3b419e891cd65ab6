"""The paper's Table IV as presets: one per rectangle, with its simulation and experiment columns.

Parameters and published values come from ``tables.json`` beside this module (a copy of the part of the
paper's tables this experiment needs).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources

COLUMNS = ("RenTL", "RetTL", "RenTS", "RetTS", "TotTD")


@dataclass(frozen=True)
class Preset:
    name: str
    size_m: tuple[float, float]
    step: int  # 1..4: the rectangle is step x 1.25 by step x 0.75 m
    simulation: dict  # column -> {"mean", "sd"}
    experiment: dict
    runs: dict  # {"simulation": 100, "experiment": 5}

    @property
    def title(self) -> str:
        return f"paper Table IV, {self.size_m[0]:.2f} x {self.size_m[1]:.2f} m"


def load_tables() -> dict:
    return json.loads(resources.files(__package__).joinpath("tables.json").read_text())


def _columns(block: dict) -> dict:
    return {c: {"mean": m, "sd": s} for c, m, s in zip(COLUMNS, block["mean"], block["sd"])}


def presets() -> dict[str, Preset]:
    t = load_tables()["table4_aggregation"]
    out = {}
    for step, row in enumerate(t["rows"], 1):
        w, l = row["size_m"]
        name = f"{w:.2f}x{l:.2f}"
        out[name] = Preset(name, (float(w), float(l)), step, _columns(row["simulation"]),
                           _columns(row["experiment"]), dict(t["runs"]))
    return out


PRESET_NAMES = ("1.25x0.75", "2.50x1.50", "3.75x2.25", "5.00x3.00")


def preset(name: str) -> Preset:
    known = presets()
    try:
        return known[name]
    except KeyError:
        raise ValueError(f"unknown preset '{name}' (one of: {', '.join(known)})") from None


def paper_constants() -> dict:
    t = load_tables()["table4_aggregation"]
    return {k: t[k] for k in ("altitude_m", "kappa_per_m2", "epsilon", "ellipsoid_abc", "control_rate_hz")}
