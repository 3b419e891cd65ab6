"""Live update rate of the GUI with many simulated vehicles.

``hail run CONFIG --gui`` runs in a process of its own: N simulated vehicles patrolling a hexagon
(the configuration of ``sim_throughput.py``), paced to the wall clock at ``--rate``. This script is
the page's side of the live connection (a WebSocket client, as the browser is): over a window of
wall time it counts the batches, the state updates of each vehicle, and the bytes, and reads the
run's clock from the batches to see that pacing held. A second client then reads slowly (one
message a second) to show that a slow page gets coalesced batches and never slows the run.

    python benchmarks/gui_update_rate.py [--quick] [--vehicles N] [--rate R]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _benchutil import flush, print_header, stop_process  # noqa: E402
from sim_throughput import patrol_config  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    for _ in range(200):
        port = random.randint(20000, 32000)
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
                return port
            except OSError:
                continue
    raise RuntimeError("no free port")


def start_run(n: int, rate: float, duration_s: float, folder: Path) -> tuple[subprocess.Popen, str]:
    cfg = patrol_config(n, duration_s).model_dump(mode="json")
    path = folder / f"gui_bench_{n}.yaml"
    path.write_text(yaml.safe_dump(cfg))
    proc = subprocess.Popen([sys.executable, "-m", "hail.cli", "run", str(path), "--gui", "--gui-port", str(free_port()),
                             "--rate", str(rate), "--no-log", "-q"], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL,
                            text=True, cwd=folder)
    for line in proc.stderr:
        if "GUI at " in line:
            url = line.split("GUI at ", 1)[1].strip()
            threading.Thread(target=lambda: [None for _ in proc.stderr], daemon=True).start()
            return proc, url
    raise RuntimeError("the run did not start its GUI")


def measure(url: str, window_s: float, read_pause_s: float = 0.0) -> dict:
    from websockets.sync.client import connect

    host = url.split("//", 1)[1].split("/", 1)[0]
    updates: dict[str, int] = {}
    batches = nbytes = 0
    first = last = None  # (wall_s, run_t_s)
    with connect(f"ws://{host}/ws", origin=f"http://{host}", open_timeout=30, max_size=None) as ws:
        hello = json.loads(ws.recv(timeout=30))
        n = len(hello["scene"]["vehicles"])
        # the launch: wait until every vehicle has been seen once
        while len(updates) < n:
            for s in json.loads(ws.recv(timeout=60)).get("states", []):
                updates[s["vehicle"]] = 0
        updates = dict.fromkeys(updates, 0)
        start = time.monotonic()
        while time.monotonic() - start < window_s:
            raw = ws.recv(timeout=30)
            msg = json.loads(raw)
            if msg.get("type") != "batch":
                continue
            now = time.monotonic()
            batches += 1
            nbytes += len(raw)
            for s in msg["states"]:
                updates[s["vehicle"]] = updates.get(s["vehicle"], 0) + 1
            first = first or (now, msg["t"])
            last = (now, msg["t"])
            if read_pause_s:
                time.sleep(read_pause_s)
    wall = last[0] - first[0]
    per_vehicle = [c / wall for c in updates.values()]
    return {"vehicles": n, "wall_s": wall, "batches_per_s": batches / wall, "bytes_per_s": nbytes / wall,
            "per_vehicle_hz_mean": statistics.mean(per_vehicle), "per_vehicle_hz_min": min(per_vehicle),
            "per_vehicle_hz_max": max(per_vehicle), "run_rate": (last[1] - first[1]) / wall}


def show(rate: float, label: str, r: dict, run_rate: bool = True) -> None:
    rr = f"{r['run_rate']:>11.2f}" if run_rate else f"{'-':>11}"
    print(f"{rate:>5g} {label:>8} {r['batches_per_s']:>10.1f} {r['per_vehicle_hz_mean']:>14.2f} "
          f"{r['per_vehicle_hz_min']:>9.2f} {r['per_vehicle_hz_max']:>9.2f} {r['bytes_per_s'] / 1000:>8.0f} {rr}")
    flush()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="a shorter window")
    p.add_argument("--vehicles", type=int, default=100)
    p.add_argument("--rate", type=float, nargs="*", default=[1.0, 10.0])
    args = p.parse_args()
    window_s = 5.0 if args.quick else 15.0
    print_header(f"GUI live update rate: {args.vehicles} simulated vehicles, a {window_s:g} s window per row")
    print(f"{'rate':>5} {'client':>8} {'batches/s':>10} {'state Hz/vehicle (mean, min, max)':>34} "
          f"{'kB/s':>8} {'run x wall':>11}")
    with tempfile.TemporaryDirectory() as tmp:
        for rate in args.rate:
            proc, url = start_run(args.vehicles, rate, 1e6, Path(tmp))
            try:
                show(rate, "fast", measure(url, window_s))
                # a slow page alongside: the fast one still sees the run paced as before
                slow: dict = {}
                reader = threading.Thread(target=lambda: slow.update(measure(url, window_s + 2, 1.0)))
                reader.start()
                time.sleep(1.0)
                show(rate, "fast+", measure(url, window_s))
                reader.join()
                show(rate, "slow 1/s", slow, run_rate=False)
            finally:
                stop_process(proc, 30)
    print("\nfast: one page reading as fast as it can; fast+: the same while a slow page (reading one message a "
          "second) is connected too; slow 1/s: that slow page (its messages wait in the socket buffers, so its run "
          "clock is stale, and is not shown).")
    print("state Hz/vehicle: state updates of each vehicle the page received per wall second (the server sends "
          "at most one per vehicle per batch, batches at most 10 a second). run x wall: the run's clock advance "
          "per wall second seen in the batches (the pacing, which a slow page must not lower).")


if __name__ == "__main__":
    main()
