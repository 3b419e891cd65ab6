"""Fuzzing the command-line flags of ``hail run``, ``hail validate`` and ``hail experiment stigmergy``:
random flag values end with exit 0, 1 or 2 and, on an error, one line ``hail: error: ...``; never a
traceback, never a hang.

``campaign(examples, seed)`` runs the same checks without pytest (a campaign runs it with large counts).
"""

from __future__ import annotations

import random
import subprocess
import sys
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from test_fuzz_config import CASE_BUDGET_S, MAX_LINE, call

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "patrol.yaml"

# Values: numbers valid and invalid (the valid ones small, so a case stays quick), paths, junk.
NUMBERS = ["0", "1", "2", "3", "-1", "-0", "0.5", "1e-300", "1e300", "1e9", "nan", "inf", "-inf", "10**18",
           str(10**18), "1" + "0" * 5000, "0x10", "1_0", " 2", "abc", "", "x" * 5000]
PATHS = ["", "/proc/hail-x", "/sys/hail-x", "/dev/full", "/dev/null", "{tmp}/f", "{tmp}/f/x", "{tmp}/new",
         "{tmp}", "x" * 300, "/", "\x00bad"]
WORDS = ["", "sim", "mock", "mavsdk", ":", "builtins:print", "os:getcwd", "json:JSONDecoder", "jsonl", "csv",
         "parquet", "x" * 5000, "-", "--", "--help"]
POLYGONS = ["0,0;1,0;0,1", "0,0;1e200,0;0,1e200", "0,0;1e-12,0;0,1e-12", "0,0;1,1;2,2", "0,0", ";;;", "a,b;c,d;e,f",
            "0,0;6,0;6,6;0,6", "nan,0;1,0;0,1", "0,0;4,0;1,1;0,4", "1e6,1e6;-1e6,1e6;0,-1e6"]

RUN_FLAGS = {"--log-dir": PATHS, "--log-format": WORDS, "--no-log": None, "--duration": NUMBERS,
             "--seed": NUMBERS, "--driver": WORDS, "-q": None, "--frobnicate": None, "--quiet": None}
EXPERIMENT_FLAGS = {"--ferries": NUMBERS, "--s-min": NUMBERS, "--s-max": NUMBERS, "--decay": NUMBERS,
                    "--side": NUMBERS, "--polygon": POLYGONS, "--duration": NUMBERS, "--runs": NUMBERS,
                    "--seed": NUMBERS, "--workers": ["0", "-1", "1", "1e9", "abc", "", str(10**18)],
                    "--profile": WORDS + ["ideal", "realistic"], "--contact-range": NUMBERS,
                    "--start": ["perimeter", "near_user", "", "x"], "--near-m": NUMBERS, "--json": None,
                    "--preset": ["table1-n1", "table1-n2", "table9", ""], "--frobnicate": None}
CONFIGS = [str(EXAMPLE), "{tmp}/missing.yaml", "/dev/zero", "{tmp}", "/proc/self/status", ""]


def _flags(rng: random.Random, table: dict, tmp: Path) -> list[str]:
    out = []
    for flag in rng.sample(sorted(table), min(len(table), rng.choice([1, 1, 2, 3]))):
        values = table[flag]
        out.append(flag)
        if values is not None:
            value = rng.choice(values).replace("{tmp}", str(tmp))
            if rng.random() < 0.5:
                out.append(value)
            else:
                out[-1] = f"{flag}={value}"
    return out


def make_argv(rng: random.Random, tmp: Path) -> list[str]:
    """One command line. Runs stay short: the duration and number of runs are bounded first, and a
    fuzzed value of either comes after (the last one wins) and is drawn from small or invalid values."""
    (tmp / "f").write_text("x")
    command = rng.choice(["run", "run", "validate", "experiment"])
    if command == "experiment":
        base = ["experiment", "stigmergy", "--preset", "table1-n2", "--runs", "1", "--duration", "20",
                "--workers", "1"]
        return base + _flags(rng, EXPERIMENT_FLAGS, tmp)
    config = rng.choice(CONFIGS if rng.random() < 0.3 else [str(EXAMPLE)]).replace("{tmp}", str(tmp))
    if command == "validate":
        return ["validate", config] + (_flags(rng, {"--frobnicate": None, "-q": None}, tmp)
                                       if rng.random() < 0.2 else [])
    return ["run", config, "--duration", "5", "--no-log" if rng.random() < 0.3 else "-q"] + _flags(rng, RUN_FLAGS, tmp)


def _well_behaved(code, stderr: str) -> bool:
    if code not in (0, 1, 2):
        return False
    if code == 0 or code == 1 and not stderr.strip():
        return True  # a failed run reports itself in its summary
    lines = [line for line in stderr.strip().splitlines() if line]
    if any(line.startswith("usage:") for line in lines):  # argparse: a usage line, then the error line
        lines = [line for line in lines if not line.startswith(("usage:", " "))]
        return len(lines) == 1 and lines[0].startswith("hail") and len(lines[0]) <= MAX_LINE
    return bool(lines) and all(line.startswith("hail: error: ") and len(line) <= MAX_LINE for line in lines)


def check_case(argv: list[str], tmp: Path, process: bool = False) -> str | None:
    """None if the command behaves; else traceback, wrong_exit or hang."""
    if process:
        try:
            p = subprocess.run([str(Path(sys.executable).with_name("hail")), *argv], capture_output=True, text=True,
                               timeout=CASE_BUDGET_S * 2, stdin=subprocess.DEVNULL, cwd=tmp)
        except subprocess.TimeoutExpired:
            return "hang"
        except ValueError:  # a NUL byte cannot be an argument of a process
            return None
        code, err = p.returncode, p.stderr + ("Traceback" if "Traceback" in p.stdout else "")
    else:
        code, err = call(argv, tmp)
    if code == "hang":
        return "hang"
    if code == "traceback" or "Traceback" in err:
        return "traceback"
    return None if _well_behaved(code, err) else "wrong_exit"


def campaign(examples: int, seed: int) -> dict:
    """Run ``examples`` random command lines (seeded); counts of each kind of failure."""
    counts = {"cases": 0, "tracebacks": 0, "wrong_exit": 0, "hangs": 0, "accepted_bad": 0}
    key = {"traceback": "tracebacks", "wrong_exit": "wrong_exit", "hang": "hangs"}
    for i in range(examples):
        with tempfile.TemporaryDirectory() as tmp:
            failure = check_case(make_argv(random.Random(seed * 1_000_003 + i), Path(tmp)), Path(tmp))
        counts["cases"] += 1
        if failure:
            counts[key[failure]] += 1
    return counts


@settings(max_examples=30, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(case_seed=st.integers(0, 2**32 - 1))
def test_random_flags_exit_0_1_or_2_with_one_line(tmp_path, case_seed):
    argv = make_argv(random.Random(case_seed), tmp_path)
    assert check_case(argv, tmp_path) is None, argv


def test_a_few_random_command_lines_through_the_real_command(tmp_path):
    for case_seed in (1, 2):
        argv = make_argv(random.Random(case_seed), tmp_path)
        assert check_case(argv, tmp_path, process=True) is None, argv


def test_the_campaign_counts_nothing_wrong():
    counts = campaign(3, seed=5)
    assert counts["cases"] == 3 and sum(counts.values()) == 3, counts
