"""Flight figures of an example configuration on emulated PX4 vehicles (or on the simulator, ``--sim``).

Starts ``python -m hail_drivers.mavsdk.emulator --count N --base-port P --profile PROFILE --truth-log F``
on free loopback ports below the ephemeral range, points the configuration's vehicles at it (addresses,
system ids, and the duration with ``--duration``), runs it in real time through the real ``mavsdk``
library, then prints:

- stigmergy: each ferry's final speed and the separation against the analytical predictions (eq. 3, P/N),
  with the % error, and the service time;
- patrol: every leg's duration (arrival to arrival, from the run log's ``waypoint`` records) against
  distance / commanded speed;
- the TRUE horizontal ground speed from the emulator's truth log (what the vehicle model flew, not what
  GPS reported) while the algorithm flies: p50, p95, max, the fraction of samples above the commanded
  speed and p95 / commanded (per sample, against that vehicle's speed requested at that time), and the
  same from the estimate the driver reported, for comparison.

``--sim`` runs the equivalent simulator configuration instead (driver sim, the vehicles starting on the
ground where the emulator boots them, the driver's 2 m/s^2 goto ramp as the acceleration limit, virtual
time): the check that the geometry itself reaches the predictions.

    .venv/bin/python benchmarks/px4_flight.py examples/stigmergy_px4.yaml --profile realistic
    .venv/bin/python benchmarks/px4_flight.py examples/patrol_px4.yaml --profile ideal --duration 120
    .venv/bin/python benchmarks/px4_flight.py examples/stigmergy_px4.yaml --sim

This is a script that prints figures, not a test: nothing here asserts.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import tempfile
import time
from bisect import bisect_right
from datetime import datetime
from itertools import pairwise
from pathlib import Path

import yaml
from _benchutil import print_header

import hail
from hail.runlog import new_run_folder

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))  # the tests' emulator process and free-port helpers
from px4_harness import Emulator, free_port_range

EMULATOR_SPACING_M = 5.0  # the emulator boots vehicle i at i * spacing metres east of the origin
GOTO_ACCEL_M_S2 = 2.0  # the MAVSDK driver's default goto ramp: the simulator's acceleration in --sim
PROGRESS_EVERY_S = 15.0


# -- the configuration ------------------------------------------------------------------------------


def on_emulator(data: dict, base_port: int) -> dict:
    """Vehicle i flies emulator vehicle i: sysid i + 1, which sends to base_port + i."""
    for i, v in enumerate(data["vehicles"]):
        v["address"] = f"udpin://127.0.0.1:{base_port + i}"
        v["options"] = {**(v.get("options") or {}), "system_id": i + 1}
    return data


def on_simulator(data: dict) -> dict:
    """The same geometry on the simulator: vehicles on the ground where the emulator boots them."""
    data["defaults"] = {"driver": "sim", "options": {"max_accel_m_s2": GOTO_ACCEL_M_S2, "stop_at_waypoints": True}}
    data["vehicles"] = [{"id": v["id"], "start": [EMULATOR_SPACING_M * i, 0.0, 0.0]}
                        for i, v in enumerate(data["vehicles"])]
    return data


def origin_arg(data: dict) -> str:
    o = data["world"]["origin"]
    return f"--origin={o['lat_deg']},{o['lon_deg']},{o['alt_m']}"


# -- progress -------------------------------------------------------------------------------------


class Progress:
    """A runner reporter: one line per vehicle every ``every_s`` of run time (these runs take minutes)."""

    def __init__(self, every_s: float):
        self.every_s = every_s
        self._next_s = 0.0
        self._swarm = ()
        self._duration_s = 0.0
        self._wall0 = time.monotonic()
        self._virtual = False

    def started(self, run, virtual: bool) -> None:
        self._swarm, self._duration_s, self._virtual = run.swarm, run.config.run.duration_s, virtual
        print(f"run started ({'virtual' if virtual else 'real'} time, {self._duration_s:g} s)", flush=True)

    def tick(self, now_s: float, force: bool = False) -> None:
        if self._virtual or (not force and now_s < self._next_s):
            return
        self._next_s = now_s + self.every_s
        parts = []
        for v in self._swarm:
            s = v.state
            p = s.position
            parts.append(f"{v.id} {s.mode or '-'} ({p.x:6.1f},{p.y:6.1f},{p.z:5.1f}) {s.speed_m_s:4.2f} m/s")
        print(f"  t={now_s:6.1f} s (wall {time.monotonic() - self._wall0:6.1f} s)  " + " | ".join(parts), flush=True)

    def finished(self) -> None:
        print(f"run finished (wall {time.monotonic() - self._wall0:.1f} s)", flush=True)


# -- the run log ---------------------------------------------------------------------------------


def read_jsonl(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


def variables(log_dir: Path, name: str) -> dict[str, list[tuple[float, object]]]:
    out: dict[str, list[tuple[float, object]]] = {}
    for rec in read_jsonl(log_dir / "variables.jsonl"):
        if rec["name"] == name:
            out.setdefault(rec["vehicle"], []).append((rec["t"], rec["value"]))
    return out


def percentile(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    if not xs:
        return math.nan
    k = q * (len(xs) - 1)
    lo, hi = math.floor(k), math.ceil(k)
    return xs[lo] + (xs[hi] - xs[lo]) * (k - lo)


def pct_error(measured: float | None, predicted: float) -> str:
    if measured is None:
        return "   n/a"
    return f"{100 * (measured / predicted - 1):+6.1f} %"


# -- figures ---------------------------------------------------------------------------------------


def stigmergy_figures(summary: dict) -> None:
    pred = summary.get("predicted") or {}
    if not pred:
        print("stigmergy: no summary (the run failed before the ferries started)")
        return
    print("stigmergy: measured vs predicted (eq. 3 final speed, P/N separation)")
    print(f"  {'':28} {'measured':>10} {'predicted':>10} {'error':>9}")
    for i, v in enumerate(summary.get("final_speeds") or []):
        print(f"  {f'final speed ferry {i + 1} (m/s)':28} {v:10.3f} {pred['final_speed']:10.3f} "
              f"{pct_error(v, pred['final_speed']):>9}")
    for key, label in (("final_speed", "mean final speed (m/s)"), ("separation", "separation (m)"),
                       ("service_time", "service time (s)")):
        m = summary.get(key)
        shown = f"{m:10.3f}" if m is not None else f"{'n/a':>10}"
        print(f"  {label:28} {shown} {pred[key]:10.3f} {pct_error(m, pred[key]):>9}")
    print(f"  speed convergence time: {summary.get('speed_convergence_time')} s; contacts: {summary.get('contacts')}")
    if summary.get("stopped") or summary.get("pauses"):
        print(f"  stopped: {summary.get('stopped')}  pauses: {summary.get('pauses')}")


def patrol_figures(params: dict, log_dir: Path, summary: dict) -> None:
    waypoints = [tuple(w) for w in params["waypoints"]]
    speed = float(params["speed_m_s"])
    arrivals = variables(log_dir, "waypoint")
    ratios = []
    print(f"patrol: leg durations (arrival to arrival) vs distance / {speed:g} m/s")
    print(f"  {'vehicle':8} {'leg':>7} {'dist m':>7} {'expected s':>10} {'took s':>7} {'ratio':>6}")
    for vid in sorted(arrivals):
        seq = arrivals[vid]
        for (t0, i0), (t1, i1) in pairwise(seq):
            dist = math.dist(waypoints[int(i0)], waypoints[int(i1)])
            expected = dist / speed
            ratios.append((t1 - t0) / expected)
            print(f"  {vid:8} {f'{i0}->{i1}':>7} {dist:7.1f} {expected:10.1f} {t1 - t0:7.1f} {ratios[-1]:6.3f}")
    if ratios:
        within = sum(abs(r - 1) <= 0.2 for r in ratios)
        print(f"  legs {len(ratios)}: ratio median {percentile(ratios, 0.5):.3f}, min {min(ratios):.3f}, "
              f"max {max(ratios):.3f}; within 20 %: {within}/{len(ratios)}")
    else:
        print("  no complete leg")
    print(f"  summary: {json.dumps({k: v for k, v in summary.items()})}")


def commanded_at(requests: list[tuple[float, float]], t: float) -> float | None:
    """The speed the vehicle was last asked for at time t (None before its first request)."""
    k = bisect_right([r[0] for r in requests], t)
    return float(requests[k - 1][1]) if k else None


def speed_table(title: str, samples: list[tuple[float, float]]) -> None:
    """samples: (ground speed, commanded speed) pairs."""
    if not samples:
        print(f"  {title}: no samples")
        return
    speeds = [s for s, _ in samples]
    ratios = [s / c for s, c in samples]

    def above(factor: float) -> str:
        return f"{100 * sum(s > factor * c for s, c in samples) / len(samples):.1f} %"

    print(f"  {title}: n {len(samples)}")
    print(f"    speed m/s        p50 {percentile(speeds, 0.5):6.3f}  p95 {percentile(speeds, 0.95):6.3f}  "
          f"max {max(speeds):6.3f}")
    print(f"    speed/commanded  p50 {percentile(ratios, 0.5):6.3f}  p95 {percentile(ratios, 0.95):6.3f}  "
          f"max {max(ratios):6.3f}")
    print(f"    above commanded: {above(1.0)} (by more than 1 %: {above(1.01)}, by more than 5 %: {above(1.05)})")


def flying_window(requests: dict, end_s: float):
    """Per vehicle, the algorithm's part of the run: from its first requested speed to the run's end."""
    return {vid: (reqs[0][0], end_s) for vid, reqs in requests.items() if reqs}


def speed_changes(requests: dict) -> dict[str, list[float]]:
    """Per vehicle, the times its requested speed took a new value (the first request included)."""
    out = {}
    for vid, reqs in requests.items():
        out[vid] = [t for k, (t, v) in enumerate(reqs) if k == 0 or v != reqs[k - 1][1]]
    return out


def settled(changes: list[float], t: float, after_s: float) -> bool:
    """More than ``after_s`` since the last change of the requested speed before t."""
    k = bisect_right(changes, t)
    return k > 0 and t - changes[k - 1] > after_s


def estimated_speeds(log_dir: Path, requests: dict, end_s: float) -> list[tuple[float, float, float, str]]:
    """(ground speed, commanded, t, vehicle) from the run log's states."""
    window = flying_window(requests, end_s)
    out = []
    for rec in read_jsonl(log_dir / "states.jsonl"):
        vid = rec["vehicle"]
        if vid not in window or not window[vid][0] <= rec["t"] <= window[vid][1] or rec["vx"] is None:
            continue
        c = commanded_at(requests[vid], rec["t"])
        if c:
            out.append((math.hypot(rec["vx"], rec["vy"]), c, rec["t"], vid))
    return out


def true_rows(truth_csv: Path, ids_by_sysid: dict[int, str], requests: dict, end_s: float, offset_s: float):
    """Rows of the emulator's truth log while the algorithm flies, with ``t`` on the run's clock
    (``offset_s``: the run clock's zero on the truth log's clock)."""
    window = flying_window(requests, end_s)
    with open(truth_csv, newline="") as f:
        for row in csv.DictReader(f):
            vid = ids_by_sysid.get(int(row["system_id"]))
            t = float(row["time_s"]) - offset_s
            if vid in window and window[vid][0] <= t <= window[vid][1]:
                yield t, vid, row


def true_speeds(rows, requests: dict) -> list[tuple[float, float, float, str]]:
    out = []
    for t, vid, row in rows:
        c = commanded_at(requests[vid], t)
        if c:
            out.append((math.hypot(float(row["vx_m_s"]), float(row["vy_m_s"])), c, t, vid))
    return out


def estimate_errors(rows) -> None:
    """The position estimate's error (what telemetry reported minus the truth), as the truth log has both."""
    horizontal, vertical = [], []
    for _, _, row in rows:
        if row.get("est_x_m") in (None, ""):
            return
        horizontal.append(math.hypot(float(row["est_x_m"]) - float(row["x_m"]), float(row["est_y_m"]) - float(row["y_m"])))
        vertical.append(abs(float(row["est_z_m"]) - float(row["z_m"])))
    if horizontal:
        print(f"  position estimate error (estimate - truth): horizontal p50 {percentile(horizontal, 0.5):.3f} "
              f"p95 {percentile(horizontal, 0.95):.3f} max {max(horizontal):.3f} m; vertical p50 "
              f"{percentile(vertical, 0.5):.3f} p95 {percentile(vertical, 0.95):.3f} max {max(vertical):.3f} m")


def speed_tables(title: str, samples, requests: dict, after_s: float = 3.0) -> None:
    """All samples, then only those more than ``after_s`` after a change of the requested speed (a new
    leg's ramp from the old speed is a transient, not a speed the vehicle holds)."""
    speed_table(title, [(s, c) for s, c, _, _ in samples])
    changes = speed_changes(requests)
    if any(len(ch) > 1 for ch in changes.values()):
        speed_table(f"{title}, more than {after_s:g} s after a change of the requested speed",
                    [(s, c) for s, c, t, vid in samples if settled(changes[vid], t, after_s)])


def truth_offset(truth_csv: Path, log_dir: Path, ids_by_sysid: dict[int, str], guess_s: float) -> tuple[float, float]:
    """The run clock's zero on the truth log's clock (seconds since the emulator started), refined from
    ``guess_s`` (the wall-clock difference of the two starts) by matching the estimate the truth log
    records beside the truth to the positions the run log received: (offset, mean mismatch in m)."""
    import numpy as np

    est: dict[str, list[tuple[float, float, float]]] = {}
    with open(truth_csv, newline="") as f:
        for row in csv.DictReader(f):
            vid = ids_by_sysid.get(int(row["system_id"]))
            if vid is not None:
                est.setdefault(vid, []).append((float(row["time_s"]), float(row["est_x_m"]), float(row["est_y_m"])))
    seen: dict[str, list[tuple[float, float, float]]] = {}
    for rec in read_jsonl(log_dir / "states.jsonl"):
        if rec["vehicle"] in est and rec["x"] is not None and math.isfinite(rec["x"]):
            seen.setdefault(rec["vehicle"], []).append((rec["t"], rec["x"], rec["y"]))
    if not seen:
        return guess_s, math.nan

    def mismatch(offset_s: float) -> float:
        errs = []
        for vid, rows in seen.items():
            e, r = np.array(est[vid]), np.array(rows)
            x = np.interp(r[:, 0] + offset_s, e[:, 0], e[:, 1])
            y = np.interp(r[:, 0] + offset_s, e[:, 0], e[:, 2])
            errs.append(np.hypot(x - r[:, 1], y - r[:, 2]))
        return float(np.mean(np.concatenate(errs)))

    candidates = guess_s + np.arange(-1.0, 1.0001, 0.01)
    best = min(candidates, key=mismatch)
    return float(best), mismatch(best)


# -- main ---------------------------------------------------------------------------------------


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", help="an example configuration, e.g. examples/stigmergy_px4.yaml")
    ap.add_argument("--profile", choices=["ideal", "realistic"], default="ideal", help="the emulator's profile")
    ap.add_argument("--duration", type=float, help="override run.duration_s")
    ap.add_argument("--emulator-seed", type=int, default=0,
                    help="the emulator's --seed (the realistic profile's draws: boot delays, home offset, estimate error)")
    ap.add_argument("--sim", action="store_true", help="run the equivalent simulator configuration instead")
    ap.add_argument("--log-dir", help="the run log's folder (default runs/px4_flight-<config>-<time>)")
    ap.add_argument("--boot-wait", type=float, default=None,
                    help="seconds between the emulator's boot and the run (default: 12 on realistic, whose vehicles "
                         "refuse to arm for 5-10 s after boot as SITL does; 0 on ideal)")
    ap.add_argument("--progress-s", type=float, default=PROGRESS_EVERY_S, help="progress line every this many s")
    args = ap.parse_args()

    data = yaml.safe_load(Path(args.config).read_text())
    if args.duration:
        data["run"]["duration_s"] = args.duration
    data["run"]["progress"] = False
    data["run"]["log"] = {**(data["run"].get("log") or {}), "format": "jsonl", "states": True}
    n = len(data["vehicles"])
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    log_dir = Path(args.log_dir) if args.log_dir else new_run_folder(
        ROOT / "runs" / f"px4_flight-{Path(args.config).stem}-{'sim' if args.sim else args.profile}-{stamp}")
    where = "simulator (virtual time)" if args.sim else f"PX4 emulator, profile {args.profile}"
    print_header(f"PX4 flight figures: {args.config} on the {where}, {n} vehicle(s), "
                 f"{data['run']['duration_s']:g} s")
    print(f"run log: {log_dir}")

    emulator = None
    truth_csv = None
    emulator_wall0 = time.time()
    if args.sim:
        data = on_simulator(data)
    else:
        base = free_port_range(n)
        truth_csv = Path(tempfile.mkdtemp(prefix="px4_flight-")) / "truth.csv"
        emu_args = ["--count", str(n), "--base-port", str(base), origin_arg(data), "--profile", args.profile,
                    "--seed", str(args.emulator_seed), "--truth-log", str(truth_csv),
                    "--duration", str(data["run"]["duration_s"] + 300)]
        print(f"emulator: python -m hail_drivers.mavsdk.emulator {' '.join(emu_args)}", flush=True)
        emulator = Emulator(emu_args, count=n)
        emulator_wall0 = time.time()  # the emulator's clock started just before it printed its vehicles
        boot_wait_s = args.boot_wait if args.boot_wait is not None else (12.0 if args.profile == "realistic" else 0.0)
        if boot_wait_s > 0:  # as one starts SITL, then the run: PX4 refuses to arm until its estimator settles
            print(f"waiting {boot_wait_s:g} s after boot before the run", flush=True)
            time.sleep(boot_wait_s)
        data = on_emulator(data, base)
    try:
        run = hail.build_run(hail.parse_config(data))
        run_wall0 = time.time()
        result = hail.run(run, log_dir=log_dir, reporter=Progress(args.progress_s))
    finally:
        if emulator is not None:
            code = emulator.stop()
            if code not in (0, None, -2, 130):
                print(f"emulator exited {code}: {emulator.stderr[-2000:]}")
    print(f"\nstopped by {result.stopped_by} at {result.run_time_s:.1f} s (wall {result.wall_time_s:.1f} s)"
          + (f"; error: {result.error}" if result.error else ""))

    summary = result.algorithm or {}
    algo = data["algorithm"]["name"]
    if algo == "stigmergy":
        stigmergy_figures(summary)
    elif algo == "patrol":
        patrol_figures(data["algorithm"]["params"], log_dir, summary)
    else:
        print(f"summary: {json.dumps(summary)}")

    name = "requested_speed_m_s"
    requests = {vid: [(t, float(v)) for t, v in seq] for vid, seq in variables(log_dir, name).items()}
    end_s = result.run_time_s
    print("ground speed while the algorithm flies (horizontal), against the commanded speed:")
    if truth_csv is not None and truth_csv.exists() and truth_csv.stat().st_size:
        ids = {i + 1: v["id"] for i, v in enumerate(data["vehicles"])}
        guess = run_wall0 - emulator_wall0
        offset, residual_m = truth_offset(truth_csv, log_dir, ids, guess)
        print(f"  truth log on the run's clock: run t = truth t - {offset:.2f} s (the starts' wall clocks said "
              f"{guess:.2f} s); the truth log's estimates then match the run log's positions to {residual_m:.3f} m "
              "on average")
        rows = list(true_rows(truth_csv, ids, requests, end_s, offset))
        speed_tables("TRUE (emulator truth log)", true_speeds(rows, requests), requests)
        estimate_errors(rows)
        print(f"  truth log: {truth_csv}")
    elif not args.sim:
        print("  TRUE: no truth log written")
    if args.sim:
        print("  the simulator flies the commanded speed exactly (its states are logged at plan changes only)")
    else:
        speed_tables("estimated (run log states)", estimated_speeds(log_dir, requests, end_s), requests)
    return 0 if result.stopped_by == "duration" and not result.error else 1


if __name__ == "__main__":
    sys.exit(main())
