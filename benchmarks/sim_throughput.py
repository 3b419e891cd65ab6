"""Simulator throughput: vehicle-events per wall second for 1 to 1000 vehicles patrolling.

Each run goes through the real runner (``hail.run``) on a configuration built with
``hail.parse_config``: sim vehicles starting airborne (start z > 0, so the simulator starts
them armed and holding and the launch only switches Autonomy Mode on), spread over a disc
and layered in altitude, flying the ``patrol`` algorithm around a hexagon inside an
octagonal geofence, with no run log. Durations shrink for the largest swarm so the total
work stays bounded.

Events are the sim world's own counter (``SimWorld.events``): every motion plan a vehicle
adopts (goto, hold, ...) plus every telemetry sample it emits (one per command, one per
arrival; no periodic telemetry with the default options). A patrol leg therefore costs about
three events: plan + sample when the goto is accepted, one sample at arrival. The script
builds each run with ``hail.build_run`` and takes the world from what the run's drivers share
(``run.drivers.resource("sim.world")``) before running it.

    python benchmarks/sim_throughput.py [--quick]
"""

from __future__ import annotations

import gc
import math
import time
from pathlib import Path

import hail

from _benchutil import flush, median, parse_args, print_header

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "patrol.yaml"
HEX_R_M = 50.0  # patrol hexagon circumradius (side 50 m: a 10 s leg at 5 m/s)
SPEED_M_S = 5.0


def patrol_config(n: int, duration_s: float, seed: int = 1) -> hail.Config:
    hexagon = [[round(HEX_R_M * math.cos(math.pi / 3 * k), 3), round(HEX_R_M * math.sin(math.pi / 3 * k), 3)]
               for k in range(6)]
    octagon = [[round(90.0 * math.cos(math.pi / 4 * k + math.pi / 8), 3),
                round(90.0 * math.sin(math.pi / 4 * k + math.pi / 8), 3)] for k in range(8)]
    golden = math.pi * (3 - math.sqrt(5))
    vehicles = []
    for i in range(n):  # a sunflower spiral over a 40 m disc, layered 10..28 m in altitude
        r, a = 40.0 * math.sqrt((i + 0.5) / n), i * golden
        vehicles.append({"id": f"v{i:04d}", "start": [round(r * math.cos(a), 3), round(r * math.sin(a), 3),
                                                      10.0 + 2.0 * (i % 10)]})
    return hail.parse_config({
        "world": {
            "origin": {"lat_deg": -35.363261, "lon_deg": 149.165230, "alt_m": 584.0},
            "geofence": {"frame": "local", "polygon": octagon, "altitude_min_m": -1.0, "altitude_max_m": 40.0},
            "limits": {"max_speed_m_s": 6.0, "max_vertical_speed_m_s": 2.0},
            "readiness": {"max_telemetry_age_s": 1.0},
        },
        "defaults": {"driver": "sim"},
        "vehicles": vehicles,
        "algorithm": {"name": "patrol", "params": {"waypoints": hexagon, "speed_m_s": SPEED_M_S}},
        "run": {"duration_s": duration_s, "seed": seed, "autonomy": "when_ready", "on_stop": "hold",
                "log": {"dir": None}},
    })


def timed_run(cfg_or_path) -> tuple[float, int, hail.RunResult]:
    gc.collect()
    t0 = time.perf_counter()
    run = hail.build_run(cfg_or_path)
    world = run.drivers.resource("sim.world")  # the run's drivers made it; the counter survives the run
    result = hail.run(run)
    wall_s = time.perf_counter() - t0
    if result.stopped_by not in ("duration", "algorithm"):
        raise SystemExit(f"run failed ({result.stopped_by}): {result.error}")
    return wall_s, world.events, result


def main(quick: bool) -> None:
    # (vehicles, virtual seconds, repeats): duration and repeats shrink as the swarm grows
    plan = [(1, 900.0, 5), (10, 900.0, 3), (100, 900.0, 1), (1000, 90.0, 1)]
    if quick:
        plan = [(1, 90.0, 1), (10, 90.0, 1), (100, 90.0, 1), (1000, 9.0, 1)]
    print(f"patrol: hexagon r = {HEX_R_M:g} m at {SPEED_M_S:g} m/s inside an 8-vertex fence; vehicles start "
          f"airborne; no run log; wall time is hail.run() end to end (connect, launch, run, stop, close), "
          f"median of the repeats shown")
    print()
    head = (f"{'vehicles':>8} {'virtual s':>10} {'wall s':>8} {'events':>9} {'events/wall s':>14} "
            f"{'wall us/event':>14} {'x real time':>12} {'arrivals':>9} {'runs':>5}")
    print(head)
    print("-" * len(head))
    flush()
    for n, duration_s, repeats in plan:
        cfg = patrol_config(n, duration_s)
        runs = [timed_run(cfg) for _ in range(repeats)]
        wall_s = median([r[0] for r in runs])
        _, events, result = runs[0]
        assert all(r[1] == events for r in runs), "event counts differ between identical seeded runs"
        arrivals = result.algorithm.get("total_arrivals", 0)
        print(f"{n:>8} {result.run_time_s:>10.1f} {wall_s:>8.3f} {events:>9} {events / wall_s:>14,.0f} "
              f"{wall_s / events * 1e6:>14.1f} {result.run_time_s / wall_s:>12,.0f} {arrivals:>9} {repeats:>5}")
        flush()
    print()

    wall_s, events, result = timed_run(EXAMPLE)
    print(f"examples/patrol.yaml via hail.run ({len(result.vehicles)} vehicles, full launch from the ground, "
          f"{result.run_time_s:g} s virtual, no run log): wall {wall_s:.3f} s, {events} events, "
          f"{result.algorithm.get('total_arrivals', 0)} arrivals, {result.run_time_s / wall_s:,.0f}x real time")


if __name__ == "__main__":
    args = parse_args(__doc__.splitlines()[0])
    print_header("HAIL simulator throughput: patrol on virtual time through the runner")
    wall0 = time.perf_counter()
    main(args.quick)
    print(f"total wall time {time.perf_counter() - wall0:.1f} s")
