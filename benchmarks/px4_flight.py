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
import subprocess
import sys
import tempfile
import time
from bisect import bisect_right
from datetime import datetime
from pathlib import Path

import yaml

from _benchutil import print_header

import hail
from hail.runlog import new_run_folder

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
from px4_harness import Emulator, free_port_range  # noqa: E402  (free ports below the ephemeral range)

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


def emulator_flags() -> str:
    """The emulator's --help text: which of --profile and --truth-log this version takes."""
    out = subprocess.run([sys.executable, "-m", "hail_drivers.mavsdk.emulator", "--help"], capture_output=True,
                         text=True, timeout=60)
    return out.stdout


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
        for (t0, i0), (t1, i1) in zip(seq, seq[1:]):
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
    above = sum(s > c for s, c in samples) / len(samples)
    above5 = sum(s > 1.05 * c for s, c in samples) / len(samples)
    print(f"  {title}: n {len(samples)}; speed p50 {percentile(speeds, 0.5):.3f}, p95 {percentile(speeds, 0.95):.3f}, "
          f"max {max(speeds):.3f} m/s; speed/commanded p50 {percentile(ratios, 0.5):.3f}, "
          f"p95 {percentile(ratios, 0.95):.3f}, max {max(ratios):.3f}; above commanded {100 * above:.1f} % "
          f"(above 1.05x {100 * above5:.1f} %)")


def flying_window(requests: dict, end_s: float):
    """Per vehicle, the algorithm's part of the run: from its first requested speed to the run's end."""
    return {vid: (reqs[0][0], end_s) for vid, reqs in requests.items() if reqs}


def estimated_speeds(log_dir: Path, requests: dict, end_s: float) -> list[tuple[float, float]]:
    window = flying_window(requests, end_s)
    out = []
    for rec in read_jsonl(log_dir / "states.jsonl"):
        vid = rec["vehicle"]
        if vid not in window or not window[vid][0] <= rec["t"] <= window[vid][1] or rec["vx"] is None:
            continue
        c = commanded_at(requests[vid], rec["t"])
        if c:
            out.append((math.hypot(rec["vx"], rec["vy"]), c))
    return out


def true_speeds(truth_csv: Path, ids_by_sysid: dict[int, str], requests: dict, end_s: float,
                offset_s: float) -> list[tuple[float, float]]:
    """From the emulator's truth log; ``offset_s``: the run clock's zero on the truth log's clock."""
    window = flying_window(requests, end_s)
    out = []
    with open(truth_csv, newline="") as f:
        for row in csv.DictReader(f):
            vid = ids_by_sysid.get(int(row["system_id"]))
            t = float(row["time_s"]) - offset_s
            if vid not in window or not window[vid][0] <= t <= window[vid][1]:
                continue
            c = commanded_at(requests[vid], t)
            if c:
                out.append((math.hypot(float(row["vx_m_s"]), float(row["vy_m_s"])), c))
    return out


def truth_offset(truth_csv: Path, emulator_wall0: float, run_wall0: float) -> float:
    """The run clock's zero on the truth log's clock. The truth log stamps rows in seconds since the
    emulator started (or in Unix time, when the stamps are that large)."""
    with open(truth_csv, newline="") as f:
        first = next(csv.DictReader(f), None)
    if first is not None and float(first["time_s"]) > 1e9:
        return run_wall0
    return run_wall0 - emulator_wall0


# -- main ---------------------------------------------------------------------------------------


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", help="an example configuration, e.g. examples/stigmergy_px4.yaml")
    ap.add_argument("--profile", choices=["ideal", "realistic"], default="ideal", help="the emulator's profile")
    ap.add_argument("--duration", type=float, help="override run.duration_s")
    ap.add_argument("--sim", action="store_true", help="run the equivalent simulator configuration instead")
    ap.add_argument("--log-dir", help="the run log's folder (default runs/px4_flight-<config>-<time>)")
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
        emu_args = ["--count", str(n), "--base-port", str(base), origin_arg(data),
                    "--duration", str(data["run"]["duration_s"] + 300)]
        flags = emulator_flags()
        for flag, value in (("--profile", args.profile), ("--truth-log", str(truth_csv))):
            if flag in flags:
                emu_args += [flag, value]
            else:
                print(f"note: this emulator has no {flag}: run without it")
        print(f"emulator: python -m hail_drivers.mavsdk.emulator {' '.join(emu_args)}", flush=True)
        emulator_wall0 = time.time()
        emulator = Emulator(emu_args, count=n)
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
        offset = truth_offset(truth_csv, emulator_wall0, run_wall0)
        speed_table("TRUE (emulator truth log)", true_speeds(truth_csv, ids, requests, end_s, offset))
    elif not args.sim:
        print("  TRUE: no truth log written")
    if args.sim:
        print("  the simulator flies the commanded speed exactly (its states are logged at plan changes only)")
    else:
        speed_table("estimated (run log states)", estimated_speeds(log_dir, requests, end_s))
    return 0 if result.stopped_by == "duration" and not result.error else 1


if __name__ == "__main__":
    sys.exit(main())
