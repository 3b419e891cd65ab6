"""The experiment's report: statistics over runs, the human-readable table and the JSON object.

How each standard deviation is taken:
- run-level metrics (separation, final speed, service time, the convergence times) give one
  value per run; mean and sd are over those run values (sd with n - 1; none for one run);
- dissemination time is per packet: mean and sd are over all packets pooled across runs
  (packets delivered in the last 10% of each run). Their spread is mostly packets waiting
  for pickup, which is what the paper's sd describes (for N = 1 close to (P/s)/sqrt(12)).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

SCHEMA = "hail.stigmergy.experiment/1"


@dataclass(frozen=True)
class Metric:
    key: str  # key in the report (and in the run summary)
    label: str
    unit: str  # "length", "speed" or "time"
    pooled: str | None = None  # summary key of per-packet values pooled across runs
    predicted: str | None = None  # key in the summary's ``predicted`` dict
    multi_only: bool = False  # only with more than one ferry


METRICS = (
    Metric("separation", "separation", "length", predicted="separation", multi_only=True),
    Metric("final_speed", "final speed", "speed", predicted="final_speed"),
    Metric("service_time", "service time", "time", predicted="service_time"),
    Metric("dissemination_time", "dissemination time", "time", pooled="dissemination_times",
           predicted="dissemination_time"),
    Metric("convergence_time", "time to convergence", "time"),
    Metric("speed_convergence_time", "speed convergence", "time"),
)

DEFINITIONS = {
    "separation": "smallest gap along the route between successive ferries at the run's end (eq.: P/N)",
    "final_speed": "mean requested speed of the ferries at the run's end (eq. 3)",
    "service_time": "mean interval between ferry visits at a user over the last 10% of the run (P/N/s*)",
    "dissemination_time": "per packet, generation until every other user holds it, packets completed in the "
                          "last 10% of the run (eq. 4)",
    "convergence_time": "service-time rule of the flights: visit intervals at every user vary by no more than "
                        "1 s over three successive laps (latest over users); runs that never converged have none",
    "speed_convergence_time": "time after which every ferry's requested speed stays within 2% of s_max - s_min "
                              "of its final value",
}


def _finite(x):
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def stats(values) -> dict:
    """``{"mean", "sd", "n"}`` of the values that are present (sd with n - 1; None below two values)."""
    arr = np.asarray([float(v) for v in values if v is not None and math.isfinite(float(v))], dtype=float)
    n = int(arr.size)
    return {"mean": float(arr.mean()) if n else None,
            "sd": float(arr.std(ddof=1)) if n > 1 else None,
            "n": n}


def build(parameters: dict, units: dict, summaries: list[dict], predicted: dict, preset=None,
          overridden: list[str] | None = None) -> dict:
    """The report object (what ``--json`` prints)."""
    ferries = parameters["ferries"]
    metrics = {}
    for m in METRICS:
        if m.multi_only and ferries < 2:
            continue
        if m.pooled:
            values = [v for s in summaries for v in (s.get(m.pooled) or ())]
            sd_over = "packets pooled across runs"
        else:
            values = [s.get(m.key) for s in summaries]
            sd_over = "runs"
        entry = {"unit": units[m.unit], **stats(values), "sd_over": sd_over,
                 "calculated": _finite(predicted.get(m.predicted)) if m.predicted else None,
                 "paper": None, "definition": DEFINITIONS[m.key]}
        if preset is not None and m.key in preset.paper:
            entry["paper"] = {k: preset.paper[m.key].get(k) for k in ("mean", "sd", "calc")}
        metrics[m.key] = entry
    service = predicted.get("service_time")
    return {
        "schema": SCHEMA,
        "experiment": "stigmergy",
        "preset": None if preset is None else {"name": preset.name, "table": preset.table, "title": preset.title,
                                               "overridden": list(overridden or [])},
        "parameters": parameters,
        "units": dict(units),
        "runs": len(summaries),
        "metrics": metrics,
        "predicted": {k: _finite(v) for k, v in predicted.items()},
        "waiting_sd": _finite(service / math.sqrt(12)) if service else None,
    }


def to_json(report: dict) -> str:
    return json.dumps(report, indent=2, allow_nan=False)


# -- the table ---------------------------------------------------------------------------


def _decimals(ref) -> int:
    """Four significant digits for values of the size of ``ref`` (at most 4 decimals)."""
    if ref is None or ref == 0:
        return 2
    return max(0, min(4, 3 - math.floor(math.log10(abs(ref)))))


def _pm(mean, sd, decimals: int) -> str:
    if mean is None:
        return "-"
    return f"{mean:.{decimals}f} ± {sd:.{decimals}f}" if sd is not None else f"{mean:.{decimals}f}"


def _geometry(p: dict, units: dict) -> str:
    length = units["length"]
    if p.get("side") is not None:
        return f"square of side {p['side']:g} {length} (P = {p['perimeter']:g} {length})"
    pts = " ".join(f"({x:g},{y:g})" for x, y in p["polygon"])
    return f"polygon {pts} (P = {p['perimeter']:.6g} {length})"


def header(report: dict) -> list[str]:
    p, u = report["parameters"], report["units"]
    contact = "co-located" if p["contact_range"] is None else f"{p['contact_range']:g} {u['length']}"
    start = p["start"] + (f" (within {p['near_m']:g} {u['length']})" if p["start"] == "near_user"
                          and p.get("near_m") is not None else "")
    ferries = f"{p['ferries']} ferr{'y' if p['ferries'] == 1 else 'ies'}"
    seeds = f"seed {p['seed']}" if p["runs"] == 1 else f"seeds {p['seed']}..{p['seed'] + p['runs'] - 1}"
    lines = [f"stigmergy: {ferries} on a {_geometry(p, u)}",
             f"  s_min {p['s_min']:g}, s_max {p['s_max']:g} {u['speed']}, T {p['decay']:g} {u['time']}, "
             f"{p['duration']:g} {u['time']} per run, {p['runs']} run(s) ({seeds}), profile {p['profile']}, "
             f"contact {contact}, start {start}"]
    pre = report.get("preset")
    if pre:
        over = f"; overridden: {', '.join(pre['overridden'])}" if pre["overridden"] else ""
        lines.append(f"  preset {pre['name']}: {pre['title']}{over}")
    return lines


def table(report: dict, preset=None) -> str:
    paper_decimals = preset.decimals if preset is not None else 2
    rows = [("metric", "unit", "paper μ ± σ", "calculated", "measured μ ± σ", "n")]
    for key, m in report["metrics"].items():
        label = next(x.label for x in METRICS if x.key == key)
        d = _decimals(m["calculated"] if m["calculated"] is not None else m["mean"])
        paper = m["paper"]
        rows.append((label, m["unit"],
                     _pm(paper["mean"], paper["sd"], paper_decimals) if paper else "-",
                     f"{m['calculated']:.{d}f}" if m["calculated"] is not None else "-",
                     _pm(m["mean"], m["sd"], d),
                     str(m["n"])))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    align = ["<", "<", ">", ">", ">", ">"]
    out = header(report) + [""]
    for i, r in enumerate(rows):
        out.append("  ".join(f"{c:{a}{w}}" for c, a, w in zip(r, align, widths)).rstrip())
        if i == 0:
            out.append("  ".join("-" * w for w in widths))
    out += [""] + notes(report, preset)
    return "\n".join(out)


def notes(report: dict, preset=None) -> list[str]:
    u = report["units"]
    runs = report["runs"]
    lines = [
        f"Calculated: eqs. (3), (4), P/N and P/N/s* for equally spaced ferries (analysis.predict).",
        f"σ of separation, final speed, service time and the convergence times: sd over the {runs} run values "
        f"(n = runs with a value).",
        f"σ of dissemination time: sd over all packets pooled across runs (n = packets completed in the last 10% "
        f"of each run); it is mostly packets waiting for pickup, which is what the paper's σ describes.",
    ]
    if report.get("waiting_sd") is not None:
        lines.append(f"  Waiting alone gives σ ≈ service time/√12 = {report['waiting_sd']:.2f} {u['time']} "
                     f"(for N = 1: (P/s)/√12).")
    conv = report["metrics"].get("convergence_time")
    if conv is not None:
        count = ("" if conv["n"] == runs else f" (no run converged within {report['parameters']['duration']:g} "
                 f"{u['time']})" if conv["n"] == 0 else f" ({conv['n']} of {runs} runs converged; the mean is over those)")
        lines.append(f"Time to convergence: the flights' rule, visit intervals at every user within 1 {u['time'].rstrip('s') or 's'} "
                     f"over three laps, latest over users{count}.")
        lines.append(f"Speed convergence: every requested speed stays within 2% of s_max - s_min of its final value.")
    if preset is not None:
        lines += list(preset.notes)
    return lines
