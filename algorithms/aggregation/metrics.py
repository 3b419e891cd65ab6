"""Table IV's times from one run's cycles and delivery log.

- rendezvous time: from the pair leaving its vertices (the cycle's start tick) until the two are within
  the exchange range (``met_s``);
- return time: from leaving the meeting point (the data exchanged: the meeting point is removed) until
  both are within the return tolerance of their vertices (``end_s``);
- TotTD: a packet born at the first vertex of a cycle's edge, at the cycle's start, is followed through
  the delivery log until every vertex holds it; TotTD is the sum of the active durations (start to end)
  of the cycles it took, the scheduled waits between cycles left out. On a rectangle, from a long side,
  that is long, short, long: 2 (RenTL + RetTL) + (RenTS + RetTS).
"""

from __future__ import annotations

import math

import numpy as np

from ..stigmergy.datastore import DeliveryLog, generated_by


def edge_kinds(vertices) -> list[str]:
    """Per edge i (vertex i to i + 1): ``long`` or ``short`` (nearer the longest or the shortest edge)."""
    n = len(vertices)
    lengths = [math.dist(vertices[i], vertices[(i + 1) % n]) for i in range(n)]
    mid = (max(lengths) + min(lengths)) / 2
    return ["long" if length >= mid - 1e-9 else "short" for length in lengths]


def cycle_rows(cycles, exchanged_by_vehicle: list[dict[int, float]], kinds: list[str]) -> list[dict]:
    """One row per finished cycle: its edge, kind, rendezvous and return times (None when timed out)."""
    rows = []
    for c in cycles:
        if c.end_s is None:
            continue
        left = [exchanged_by_vehicle[i].get(c.index) for i in c.pair]
        left_s = max(left) if all(t is not None for t in left) else None
        ok = not c.timed_out and c.met_s is not None and left_s is not None
        rows.append({
            "index": c.index, "edge": c.rendezvous.edge, "kind": kinds[c.rendezvous.edge],
            "start_s": c.start_s, "met_s": c.met_s, "left_s": left_s, "end_s": c.end_s,
            "rendezvous_s": c.met_s - c.start_s if ok else None,
            "return_s": c.end_s - left_s if ok else None,
            "timed_out": c.timed_out,
        })
    return rows


def _holds_from(log: DeliveryLog, users: int):
    arrivals = log.arrival_times(users)

    def first_holding(user: int, origin: int, mark: int) -> float | None:
        series = arrivals.get((user, origin))
        if series is None:
            return None
        times, marks = series
        k = int(np.searchsorted(marks, mark, side="left"))
        return float(times[k]) if k < len(marks) else None

    return first_holding


def disseminations(rows: list[dict], log: DeliveryLog, users: int, packet_period_s: float) -> list[dict]:
    """For each cycle as the first: the packet born at its edge's first vertex at its start; when every
    vertex held it, over how many cycles, and TotTD (their active durations summed)."""
    first_holding = _holds_from(log, users)
    out = []
    for n, row in enumerate(rows):
        origin = row["edge"]
        mark = generated_by(row["start_s"], packet_period_s)
        if mark < 1 or row["timed_out"]:
            continue
        times = [first_holding(u, origin, mark) for u in range(users) if u != origin]
        if any(t is None for t in times):
            continue  # never reached every vertex within the run
        done_s = max(times)
        last = next((m for m in range(n, len(rows)) if rows[m]["start_s"] <= done_s <= rows[m]["end_s"]), None)
        if last is None:
            continue
        taken = rows[n:last + 1]
        out.append({"first_cycle": row["index"], "kind": row["kind"], "origin": origin, "packet": mark,
                    "delivered_s": done_s - row["start_s"], "cycles": len(taken),
                    "kinds": [r["kind"] for r in taken],
                    "total_s": sum(r["end_s"] - r["start_s"] for r in taken)})
    return out


def mean_of(values) -> float | None:
    vals = [v for v in values if v is not None]
    return sum(vals) / len(vals) if vals else None


def table_times(rows: list[dict], diss: list[dict]) -> dict:
    """The run's RenTL, RetTL, RenTS, RetTS (means over its cycles of each kind) and TotTD (from its
    first cycle on a long side)."""
    def of(kind, key):
        return mean_of(r[key] for r in rows if r["kind"] == kind)

    first_long = next((d for d in diss if d["kind"] == "long"), None)
    return {"RenTL": of("long", "rendezvous_s"), "RetTL": of("long", "return_s"),
            "RenTS": of("short", "rendezvous_s"), "RetTS": of("short", "return_s"),
            "TotTD": first_long["total_s"] if first_long else None}
