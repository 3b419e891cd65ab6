"""Instructions per Table I ferry leg, counted by callgrind: a figure that other load on a shared
machine does not move (timings do), for comparing two trees.

    python benchmarks/leg_instructions.py [--quick]    # 10 runs of each row, ~2 min (--quick: 3, ~1 min,
                                                       # rougher: the first runs' one-off costs weigh more)

It runs this script twice under ``valgrind --tool=callgrind``: once importing everything and
running nothing, once running N runs of each Table I row in-process (the experiment's own sweep,
one worker). The difference, divided by the legs flown, is the cost of a leg with its share of
each run's set-up. Needs valgrind (Debian: ``apt-get install valgrind``).
"""

from __future__ import annotations

import re
import sys

from _benchutil import callgrind_count, parse_args, print_header


def _child(runs: int) -> None:
    from stigmergy_table1 import _Silent, settings_of

    from hail_algorithms.experiments.stigmergy.experiment import sweep

    legs = 0
    for name in ("table1-n1", "table1-n2") if runs else ():
        s = settings_of(name, runs)
        legs += sum(r["contacts"] for r in sweep(s, 1, _Silent(runs)))
    print(f"legs {legs}")


def _counted(runs: int) -> tuple[int, int]:
    """(legs, instructions) of a child running ``runs`` runs per row."""
    instructions, stdout = callgrind_count(__file__, "--child", str(runs))
    legs = re.search(r"^legs (\d+)$", stdout, re.M)
    if legs is None:
        raise SystemExit(f"the child printed no leg count:\n{stdout[-2000:]}")
    return int(legs.group(1)), instructions


def main() -> None:
    if len(sys.argv) == 3 and sys.argv[1] == "--child":
        _child(int(sys.argv[2]))
        return
    args = parse_args(__doc__.splitlines()[0])
    runs = 3 if args.quick else 10
    print_header("HAIL benchmark: instructions per Table I ferry leg (callgrind)")
    _, start_up = _counted(0)
    legs, total = _counted(runs)
    print(f"{runs} runs of each row, {legs} legs; start-up {start_up:,} instructions")
    print(f"instructions per leg: {(total - start_up) / legs:,.0f}")


if __name__ == "__main__":
    main()
