"""The experiment's report: Table IV's five times per rectangle beside the paper's simulation and
experiment columns, the growth of TotTD per size step, and safety as measured.

Every time is one value per run (a run's mean over its cycles of that kind; TotTD from its first
long-side cycle); mean and sd are over runs (sd with n - 1), as the paper's are over its 100 runs.
"""

from __future__ import annotations

from hail_algorithms.experiments.stigmergy.report import _pm, stats, to_json

from .presets import COLUMNS

SCHEMA = "hail.aggregation.experiment/1"

DEFINITIONS = {
    "RenTL": "rendezvous along a long side: from the pair leaving its vertices until the two are within "
             "exchange_range_m of each other",
    "RetTL": "return along a long side: from leaving the meeting point (data exchanged, the meeting point "
             "removed) until both are within return_tolerance_m of their vertices",
    "RenTS": "rendezvous along a short side (as RenTL)",
    "RetTS": "return along a short side (as RetTL)",
    "TotTD": "a packet born at a long side's first vertex when that pair leaves: the active durations of the "
             "cycles it took to reach all four vertices (long, short, long), scheduled waits left out",
}

__all__ = ["SCHEMA", "DEFINITIONS", "build_row", "build", "table", "to_json"]


def build_row(size_m, summaries: list[dict], preset=None) -> dict:
    metrics = {}
    for c in COLUMNS:
        entry = {"unit": "s", **stats([s.get(c) for s in summaries]), "paper": None}
        if preset is not None:
            entry["paper"] = {"simulation": preset.simulation[c], "experiment": preset.experiment[c]}
        metrics[c] = entry
    seps = [s["min_separation_m"] for s in summaries if s.get("min_separation_m") is not None]
    diss = [d for s in summaries for d in s.get("disseminations", ())[:1]]
    kinds = sorted({"-".join(d["kinds"]) for s in summaries for d in s.get("disseminations", ())
                    if d["kind"] == "long"})
    return {
        "size_m": [float(size_m[0]), float(size_m[1])],
        "preset": None if preset is None else preset.name,
        "step": None if preset is None else preset.step,
        "runs": len(summaries),
        "metrics": metrics,
        "safety": {
            "min_separation_m": min(seps) if seps else None,
            "safety_distance_m": summaries[0].get("safety_distance_m") if summaries else None,
            "outside_fence_samples": sum(s.get("outside_fence_samples") or 0 for s in summaries),
            "max_commanded_speed_m_s": max((s.get("max_commanded_speed_m_s") or 0.0) for s in summaries)
                                       if summaries else None,
            "rejected_commands": sum(s.get("rejected_commands", 0) for s in summaries),
        },
        "messages": {k: sum((s.get("messages") or {}).get(k) or 0 for s in summaries)
                     for k in ("data", "data_reply", "medium_total", "coordination")},
        "dissemination": {"runs_reaching_all": sum(1 for s in summaries if s.get("TotTD") is not None),
                          "long_side_paths": kinds,
                          "delivered_s": stats([d["delivered_s"] for d in diss])},
        "timeouts": sum(s.get("timeouts", 0) for s in summaries),
        "trackers_agree": all(s.get("trackers_agree") for s in summaries),
    }


def growth(rows: list[dict]) -> list[dict]:
    """TotTD from one rectangle to the next, measured and the paper's (only for presets in order)."""
    out = []
    for a, b in zip(rows, rows[1:]):
        ma, mb = a["metrics"]["TotTD"]["mean"], b["metrics"]["TotTD"]["mean"]
        entry = {"from": a["preset"] or a["size_m"], "to": b["preset"] or b["size_m"],
                 "TotTD_s": None if ma is None or mb is None else mb - ma,
                 "TotTD_pct": None if not ma or mb is None else 100 * (mb / ma - 1),
                 "paper": None}
        pa, pb = a["metrics"]["TotTD"]["paper"], b["metrics"]["TotTD"]["paper"]
        if pa and pb:
            sa, sb = pa["simulation"]["mean"], pb["simulation"]["mean"]
            ea, eb = pa["experiment"]["mean"], pb["experiment"]["mean"]
            entry["paper"] = {"simulation_s": sb - sa, "simulation_pct": 100 * (sb / sa - 1),
                              "experiment_s": eb - ea, "experiment_pct": 100 * (eb / ea - 1)}
        out.append(entry)
    return out


def build(parameters: dict, rows: list[dict], secret_source: str, fitted: dict, thresholds: dict) -> dict:
    return {
        "schema": SCHEMA,
        "experiment": "aggregation",
        "parameters": parameters,
        "fitted": fitted,
        "thresholds": thresholds,
        "secret": {"source": secret_source},
        "rows": rows,
        "growth": growth(rows),
        "definitions": DEFINITIONS,
    }


# -- the table ---------------------------------------------------------------------------


def _cell(entry: dict | None) -> str:
    if entry is None:
        return "-"
    return _pm(entry["mean"], entry["sd"], 2)


def table(report: dict) -> str:
    p = report["parameters"]
    seeds = f"seeds {p['seed']}..{p['seed'] + p['runs'] - 1}" if p["runs"] > 1 else f"seed {p['seed']}"
    out = [f"aggregation: 4 vehicles at {p['altitude_m']:g} m, {p['runs']} run(s) per rectangle ({seeds}), "
           f"{p['cycles_per_run']} rendezvous per run, {p['control_rate_hz']:g} Hz",
           f"  gains: attraction {p['attraction_gain']:g}, repulsion {p['repulsion_gain']:g} "
           f"(k = 2 kappa K = {2 * p['kappa_per_m2'] * p['attraction_gain']:.3g} /s); speed <= "
           f"{p['max_speed_m_s']:g} m/s; thresholds: met within {report['thresholds']['exchange_range_m']:g} m, "
           f"back within {report['thresholds']['return_tolerance_m']:g} m",
           f"  secret: {report['secret']['source']}", ""]
    header = ("rectangle", "metric", "measured μ ± σ", "paper sim μ ± σ", "paper exp μ ± σ")
    lines = [header]
    for row in report["rows"]:
        w, l = row["size_m"]
        for k, c in enumerate(("RenTL", "RetTL", "RenTS", "RetTS", "TotTD")):
            m = row["metrics"][c]
            paper = m["paper"]
            lines.append((f"{w:.2f} x {l:.2f} m" if k == 0 else "", c, _cell(m),
                          _cell(paper["simulation"]) if paper else "-", _cell(paper["experiment"]) if paper else "-"))
    widths = [max(len(r[i]) for r in lines) for i in range(len(header))]
    align = ["<", "<", ">", ">", ">"]
    for i, r in enumerate(lines):
        out.append("  ".join(f"{c:{a}{w}}" for c, a, w in zip(r, align, widths)).rstrip())
        if i == 0:
            out.append("  ".join("-" * w for w in widths))
    if report["growth"]:
        out += ["", "TotTD growth per size step:"]
        for g in report["growth"]:
            paper = g["paper"]
            tail = (f"   paper: sim {paper['simulation_s']:+.2f} s ({paper['simulation_pct']:+.0f}%), "
                    f"flights {paper['experiment_s']:+.2f} s ({paper['experiment_pct']:+.0f}%)" if paper else "")
            meas = "-" if g["TotTD_s"] is None else f"{g['TotTD_s']:+.2f} s ({g['TotTD_pct']:+.0f}%)"
            out.append(f"  {g['from']} -> {g['to']}: {meas}{tail}")
        out.append("  paper (text): ~14% per step in simulation; 1.9 s per step in simulation, 5.9 s in the flights")
    out += ["", "Safety and messages (over every run):"]
    for row in report["rows"]:
        s, msg, d = row["safety"], row["messages"], row["dissemination"]
        w, l = row["size_m"]
        sep = "-" if s["min_separation_m"] is None else f"{s['min_separation_m']:.3f}"
        out.append(f"  {w:.2f} x {l:.2f} m: min separation {sep} m (safety distance {s['safety_distance_m']:g} m), "
                   f"fastest command {s['max_commanded_speed_m_s']:.2f} m/s, outside the fence "
                   f"{s['outside_fence_samples']} samples; messages: {msg['data'] + msg['data_reply']} data, "
                   f"{msg['coordination']} coordination; packet reached all four in {d['runs_reaching_all']}/"
                   f"{row['runs']} runs ({', '.join(d['long_side_paths']) or '-'}); timeouts {row['timeouts']}")
    return "\n".join(out)
