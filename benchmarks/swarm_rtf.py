"""Real-time factor of a swarm under velocity control: N simulated vehicles, each sent
``set_velocity`` at 10 Hz for 60 s of virtual time, inside a geofence and without one.

    python benchmarks/swarm_rtf.py [--quick]    # 10, 100, 1000, 3000 vehicles (--quick: 10, 100, 1000; 10 s)

Each run is a complete ``hail.run`` of a small algorithm registered here: every vehicle
(sim driver, starting airborne, layered in altitude) loops ``await agent.set_velocity(v)``
then ``await clock.sleep(0.1)``, v turning slowly so that every vehicle circles well inside
the fence. The real-time factor is virtual seconds over CPU seconds of the whole run
(``time.process_time``: the machine is shared), and the cost per command is CPU seconds over
commands sent, everything included (connect, launch, the gate, the bounds, the fence guard,
the simulator, stop, close). The floor column is the bare asyncio skeleton of a ferry leg
(benchmarks/_floor.py), timed in this process, for reading the figures as ratios. A last run
sends each velocity of 1000 fenced vehicles straight to the sim driver, past the agent
(``VelocityLoop``'s ``direct`` param): the simulator's and the Vehicle's telemetry path's share of a command.
"""

from __future__ import annotations

import gc
import math
import time

import hail
from hail import Algorithm, AlgorithmContext, Vec3, clock, registry, together

from _benchutil import flush, parse_args, print_header
from _floor import floor_us_per_leg

PERIOD_S = 0.1  # 10 Hz
SPEED_M_S = 1.0
TURN_RAD_S = 0.2  # the velocity turns: a circle of radius SPEED / TURN = 5 m
FENCE_HALF_M = 400.0
TARGET_RTF = 5.0


class VelocityLoop(Algorithm):
    """Every vehicle: a new velocity every ``PERIOD_S``, turning at ``TURN_RAD_S``."""

    def __init__(self, params=None):
        super().__init__(params)
        self.commands = 0
        # params ``direct``: each velocity goes straight to the sim driver, past the agent (its gate,
        # checks, bounds, fence guard and dispatch): what the simulator itself costs under the same loop
        self.direct = bool((params or {}).get("direct", False))

    async def run(self, ctx: AlgorithmContext) -> None:
        await together((f"vel-{a.id}", self._fly(a, k)) for k, a in enumerate(ctx.agents))

    async def _fly(self, agent, k: int) -> None:
        await agent.wait_autonomous()
        phase = k * 0.7
        t0 = clock.now()
        send = _driver_set_velocity(agent) if self.direct else agent.set_velocity
        while True:
            a = phase + TURN_RAD_S * (clock.now() - t0)
            await send((SPEED_M_S * math.cos(a), SPEED_M_S * math.sin(a), 0.0))
            self.commands += 1
            await clock.sleep(PERIOD_S)


def _driver_set_velocity(agent):
    driver = agent._v.driver  # the Vehicle's driver: this benchmark measures what lies under the agent
    return lambda v: driver.set_velocity(Vec3(*v))


def swarm_config(n: int, duration_s: float, fenced: bool, direct: bool = False) -> hail.Config:
    side = math.ceil(math.sqrt(n))
    vehicles = [{"id": f"v{i:04d}", "start": [-300.0 + 600.0 * (i % side) / side, -300.0 + 600.0 * (i // side) / side,
                                              10.0 + 2.0 * (i % 10)]} for i in range(n)]
    world = {"limits": {"max_speed_m_s": 5.0, "max_vertical_speed_m_s": 2.0}}
    if fenced:
        h = FENCE_HALF_M
        world["geofence"] = {"polygon": [[-h, -h], [h, -h], [h, h], [-h, h]], "altitude_min_m": -1.0,
                             "altitude_max_m": 60.0}
    return hail.parse_config({
        "world": world,
        "defaults": {"driver": "sim"},
        "vehicles": vehicles,
        "algorithm": {"name": "bench_velocity_loop", "params": {"direct": direct}},
        "run": {"duration_s": duration_s, "seed": 1, "progress": False, "log": {"dir": None}},
    })


def timed(n: int, duration_s: float, fenced: bool, direct: bool = False) -> tuple[float, float, int, float]:
    """(CPU s, wall s, commands, virtual s) of one run (``direct``: past the agent, as ``VelocityLoop`` says)."""
    cfg = swarm_config(n, duration_s, fenced, direct)
    gc.collect()
    c0, w0 = time.process_time(), time.perf_counter()
    result = hail.run(cfg, stop_on_signals=False)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    if result.stopped_by not in ("duration", "algorithm"):
        raise SystemExit(f"run failed ({result.stopped_by}): {result.error}")
    commands = result.algorithm.get("commands", 0)
    return cpu, wall, commands, result.run_time_s


class _Counted(VelocityLoop):
    def summary(self) -> dict:
        return {"commands": self.commands}


def main() -> None:
    args = parse_args(__doc__.splitlines()[0])
    registry.register(registry.ALGORITHMS, "bench_velocity_loop", _Counted)
    duration_s = 10.0 if args.quick else 60.0
    sizes = (10, 100, 1000) if args.quick else (10, 100, 1000, 3000)
    print_header("HAIL benchmark: swarm real-time factor under 10 Hz set_velocity (simulator, virtual time)")
    floor_us = floor_us_per_leg()
    print(f"{duration_s:g} s virtual per run; x real time = virtual s / CPU s; floor (bare asyncio leg): "
          f"{floor_us:.2f} us CPU\n")
    print(f"{'vehicles':>8} {'fence':>6} {'CPU s':>8} {'wall s':>8} {'commands':>9} {'us/cmd':>8} "
          f"{'x floor':>8} {'x real time':>12}")
    for n in sizes:
        for fenced in (True, False):
            cpu, wall, commands, virtual_s = timed(n, duration_s, fenced)
            us = cpu / max(1, commands) * 1e6
            print(f"{n:>8} {'yes' if fenced else 'no':>6} {cpu:>8.2f} {wall:>8.2f} {commands:>9} {us:>8.1f} "
                  f"{us / floor_us:>8.2f} {virtual_s / cpu:>12.2f}")
            flush()
    n = 1000
    cpu, wall, commands, virtual_s = timed(n, duration_s, True, direct=True)
    print(f"\nunder the agent: {n} vehicles in a fence, each velocity sent straight to the sim driver (no gate, "
          f"checks, bounds or fence guard; telemetry still through the Vehicle): "
          f"{cpu / max(1, commands) * 1e6:.1f} us/cmd, x{virtual_s / cpu:.2f} real time")
    print(f"target: 1000 vehicles in a fence at >= {TARGET_RTF:g}x real time (<= ~20 us CPU per command)")


if __name__ == "__main__":
    main()
