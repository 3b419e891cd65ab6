"""Instructions per command, agent path against the bare mock driver, counted by callgrind: the
ratio of ``core_overhead.py`` as a figure that other load on a shared machine does not move.

    python benchmarks/command_instructions.py [--quick]    # ~6 min (--quick: N = 1000, ~4 min); needs valgrind

For goto, set_velocity and hold, on the agent path (``await vehicle.agent.<cmd>``) and on the bare
driver (``await driver.<cmd>``), it runs ``core_overhead.py``'s set-up and timed loop under
``valgrind --tool=callgrind``: once with only the 200-call warm-up of every command, and once per
command with N calls of it after that. The difference over N is one command with its
``await asyncio.sleep(0)`` and everything it schedules (the telemetry sample; behind the agent, the
Vehicle's pump and the safety monitor).
"""

from __future__ import annotations

import asyncio
import gc
import sys

import hail

from _benchutil import callgrind_count, flush, parse_args, print_header

WARM_UP = 200
COMMANDS = ("goto", "set_velocity", "hold")


def _child(path: str, command: str, n: int) -> None:
    """Warm up every command on ``path``, then ``n`` calls of ``command`` (``none``: the baseline)."""
    import core_overhead as co

    async def run() -> None:
        vehicle, direct, drain = await co.make_pair()
        target = vehicle.agent if path == "agent" else direct
        calls = {c: (getattr(target, c), agent_args if path == "agent" else driver_args)
                 for c, (agent_args, driver_args) in co.command_args(WARM_UP + n).items()}
        for fn, args in calls.values():
            await co.time_loop(fn, args[:WARM_UP])
        if command == "none":
            gc.collect()  # as the timed loop does first
        else:
            fn, args = calls[command]
            await co.time_loop(fn, args[WARM_UP:])
        await vehicle.close()
        await direct.close()
        await asyncio.gather(drain, return_exceptions=True)

    hail.run_virtual(run(), livelock_after_s=3600.0)


def per_command(path: str, n: int) -> dict[str, float]:
    """Instructions per call of each command on ``path``, over the baseline of the warm-ups alone."""
    base, _ = callgrind_count(__file__, "--child", path, "none", str(n))
    return {c: (callgrind_count(__file__, "--child", path, c, str(n))[0] - base) / n for c in COMMANDS}


def main() -> None:
    if len(sys.argv) == 5 and sys.argv[1] == "--child":
        _child(sys.argv[2], sys.argv[3], int(sys.argv[4]))
        return
    args = parse_args(__doc__.splitlines()[0])
    n = 1_000 if args.quick else 5_000
    print_header("HAIL benchmark: instructions per command, agent path vs MockDriver (callgrind)")
    print(f"N = {n} awaited calls after a {WARM_UP}-call warm-up; core_overhead.py's vehicles, fence and commands")
    print()
    agent = per_command("agent", n)
    driver = per_command("driver", n)
    print(f"  {'command':<14} {'agent':>10} {'driver':>10} {'overhead':>10} {'ratio':>7}")
    print(f"  {'':<14} {'instr/cmd':>10} {'instr/cmd':>10} {'instr/cmd':>10}")
    for command in COMMANDS:
        a, d = agent[command], driver[command]
        print(f"  {command:<14} {a:>10,.0f} {d:>10,.0f} {a - d:>10,.0f} {a / d:>6.2f}x")
    flush()
    print()
    print("target (in CPU time, core_overhead.py): at most 2x the bare mock and at most 20 us per command")


if __name__ == "__main__":
    main()
