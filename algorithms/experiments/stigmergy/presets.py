"""The paper's stigmergy experiments as presets: Table I (simulation, 6 x 6-unit square)
and Table II (emulation, 5 x 5-km square), one preset per row.

Parameters and published values come from ``tables.json`` beside this module (a copy of
the part of the paper's tables this experiment needs). Every preset gives the experiment's
options (same names as the command-line options) and the paper's values per metric.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib import resources

# Unit systems: Table I speaks of units and steps, everything else of metres and seconds.
STEP_UNITS = {"length": "units", "time": "steps", "speed": "units/step"}
SI_UNITS = {"length": "m", "time": "s", "speed": "m/s"}


@dataclass(frozen=True)
class Preset:
    name: str
    table: str  # "I" or "II"
    title: str
    options: dict  # experiment option name -> value
    paper: dict  # metric name -> {"mean", "sd", "calc"}
    units: dict
    decimals: int  # how the paper prints its values
    notes: tuple[str, ...] = field(default=())


def load_tables() -> dict:
    """The copy of the paper's Tables I and II shipped with this package."""
    return json.loads(resources.files(__package__).joinpath("tables.json").read_text())


def _table1(tables: dict) -> list[Preset]:
    t = tables["table1_stigmergy_simulation"]
    out = []
    for row in t["rows"]:
        n = row["ferries"]
        paper = {"final_speed": row["final_speed"], "dissemination_time": row["dissemination_steps"]}
        if row.get("separation"):
            paper["separation"] = row["separation"]
        notes = ()
        if n == 2:
            notes = ("paper (text): the dual-ferry speeds converge to s* < s_max within 300 steps",)
        out.append(Preset(
            name=f"table1-n{n}", table="I",
            title=f"paper Table I, {n} ferr{'y' if n == 1 else 'ies'}: simulation on a "
                  f"{t['geometry']['side_units']} x {t['geometry']['side_units']}-unit square",
            options={"ferries": n, "s_min": row["s_min"], "s_max": row["s_max"], "decay": float(row["T"]),
                     "side": float(t["geometry"]["side_units"]), "polygon": None, "duration": float(t["steps"]),
                     "runs": t["runs"], "profile": "ideal", "contact_range": None, "start": "perimeter",
                     "near_m": None},
            paper=paper, units=STEP_UNITS, decimals=2, notes=notes))
    return out


def _table2(tables: dict) -> list[Preset]:
    t = tables["table2_stigmergy_emulation"]
    out = []
    for row in t["rows"]:
        n = row["ferries"]
        paper = {"final_speed": row["final_speed_m_s"], "service_time": row["service_time_s"],
                 "dissemination_time": row["dissemination_s"]}
        side = float(t["geometry"]["side_m"])
        out.append(Preset(
            name=f"table2-n{n}", table="II",
            title=f"paper Table II, {n} ferries: emulation on a {side / 1000:g} x {side / 1000:g}-km square",
            options={"ferries": n, "s_min": row["s_min"], "s_max": row["s_max"], "decay": float(row["T"]),
                     "side": side, "polygon": None, "duration": float(t["duration_s"]), "runs": t["runs"],
                     "profile": "emulation", "contact_range": float(t["comm_range_m"]), "start": "near_user",
                     "near_m": 100.0},
            paper=paper, units=SI_UNITS, decimals=1))
    return out


def presets() -> dict[str, Preset]:
    tables = load_tables()
    return {p.name: p for p in _table1(tables) + _table2(tables)}


PRESET_NAMES = ("table1-n1", "table1-n2", "table2-n2", "table2-n3")


def preset(name: str) -> Preset:
    known = presets()
    try:
        return known[name]
    except KeyError:
        raise ValueError(f"unknown preset '{name}' (one of: {', '.join(known)})") from None
