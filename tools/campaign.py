"""The hostile-input campaign, on demand: every fuzzer of the test suite run with a large budget, and
one table of what went wrong.

    python tools/campaign.py              # the full campaign (several minutes)
    python tools/campaign.py --quick      # a tenth of it
    python tools/campaign.py --only gate --only config --seed 7

Each row is one fuzzer's ``campaign(examples, seed)`` (they live beside their tests, in ``tests/``),
which runs the same check its test runs, counted instead of stopping at the first failure. Columns:
cases run; tracebacks (an exception that is not the SDK's own answer); wrong exit codes; hangs (a
case that did not end within its bound); accepted-but-bad (a bad input that was taken); escapes (a
vehicle outside its fence, a command reaching the driver that should not have, a step the gate's
reference model did not predict). Every column but cases should read 0. The exit status is 1 when
one does not.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1] / "tests"
COLUMNS = ("tracebacks", "wrong_exit", "hangs", "accepted_bad", "escapes")

# name: (test module, function, examples in the full campaign, what one example is)
FUZZERS = {
    "gate": ("test_gate_properties", "campaign", 3000, "random gate sequences (8-40 steps)"),
    "agent": ("test_fuzz_agent", "campaign", 1100, "bad calls into the agent, both paths"),
    "geofence": ("test_fuzz_geofence", "campaign", 70000, "containment checks against shapely"),
    "fence-motion": ("test_fuzz_fence_motion", "campaign", 450, "velocity/goto sequences on the simulator"),
    "config": ("test_fuzz_config", "campaign", 600, "mutated configs through validate and run"),
    "cli": ("test_fuzz_cli", "campaign", 1200, "random flags of hail run/validate/experiment"),
    "emulator": ("test_px4_emulator_flags", "campaign", 1000, "random flags of hail emulate px4"),
    "signals": ("test_signal_cases", "campaign_signals", 14, "SIGINT/SIGTERM against real hail run processes"),
}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="a tenth of the full budget")
    p.add_argument("--scale", type=float, default=1.0, help="multiply every budget by this (default 1)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--only", action="append", choices=sorted(FUZZERS), help="run only these (repeatable)")
    args = p.parse_args(argv)
    sys.path.insert(0, str(TESTS))
    names = args.only or list(FUZZERS)
    head = f"{'fuzzer':<13} {'cases':>7} " + " ".join(f"{c:>12}" for c in COLUMNS) + f" {'cpu s':>7}  what"
    print(head)
    print("-" * len(head))
    total = {c: 0 for c in ("cases", *COLUMNS)}
    for name in names:
        module, function, examples, what = FUZZERS[name]
        examples = max(1, round(examples * args.scale * (0.1 if args.quick else 1.0)))
        run = getattr(importlib.import_module(module), function)
        t0_s = time.process_time()
        counts = run(examples, args.seed)
        cpu_s = time.process_time() - t0_s
        for c in total:
            total[c] += counts.get(c, 0)
        extra = {k: v for k, v in counts.items() if k not in total}
        print(f"{name:<13} {counts.get('cases', 0):>7} " + " ".join(f"{counts.get(c, 0):>12}" for c in COLUMNS)
              + f" {cpu_s:>7.1f}  {what}" + (f" {extra}" if extra else ""), flush=True)
    print("-" * len(head))
    print(f"{'total':<13} {total['cases']:>7} " + " ".join(f"{total[c]:>12}" for c in COLUMNS))
    return 1 if any(total[c] for c in COLUMNS) else 0


if __name__ == "__main__":
    sys.exit(main())
