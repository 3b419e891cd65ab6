"""Fuzzing the configuration schema: mutated example configs through ``hail validate`` and then
``hail run``. Every case ends with exit 0 (valid, and a run that works) or exit 2 with one-line
errors; never a traceback, never exit 1 for a configuration problem, never a hang.

``campaign(examples, seed)`` runs the same checks without pytest (a campaign runs it with large counts).
"""

from __future__ import annotations

import contextlib
import copy
import io
import math
import os
import random
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = [ROOT / "examples" / "patrol.yaml", ROOT / "examples" / "stigmergy.yaml"]
CASE_BUDGET_S = 20.0  # a case still running after this is a hang (a real case takes well under 1 s)
RUN_DURATION = "5"  # run-time seconds of each run: enough to launch and start the algorithm
MAX_LINE = 450

HOSTILE = [None, True, 0, -1, 1e308, -1e308, 10**30, math.nan, math.inf, -math.inf, "", "x" * 20_000, "1", [], {},
           [1, 2], {"a": 1}, ":", "builtins:print", "os:getcwd", "json:JSONDecoder", "hail.testing.mock:MockDriver",
           1e-300, 0.5, 3, [0, 0, 0], [[0, 0], [0, 0], [0, 0]], [math.nan, 0, 0], "sim", "mock", "\x00\n\t"]


class _Hang(BaseException):
    """Raised by the alarm into a case that overran its budget."""


class _Budget:
    """Interrupt the current (main-thread) call after ``seconds``, and again every 0.5 s until it
    returns: a virtual-time livelock has no other way out in-process."""

    def __init__(self, seconds: float):
        self.seconds, self.active = seconds, False

    def _fire(self, *_):
        if self.active:
            raise _Hang

    def __enter__(self):
        self._old = signal.signal(signal.SIGALRM, self._fire)
        self.active = True
        signal.setitimer(signal.ITIMER_REAL, self.seconds, 0.5)
        return self

    def __exit__(self, *exc):
        self.active = False
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, self._old)
        return False


def call(argv: list[str], cwd: Path, budget_s: float = CASE_BUDGET_S) -> tuple[int | str, str]:
    """``hail.cli.main(argv)`` in this process: (exit code, or "traceback" / "hang"; stderr)."""
    from hail.cli import main

    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                with _Budget(budget_s):
                    code = main(argv)
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else 2
            except _Hang:
                return "hang", err.getvalue()
            except Exception as exc:  # what a user would see as a traceback
                return "traceback", f"{err.getvalue()}Traceback: {type(exc).__name__}: {exc!s:.300}"
    finally:
        os.chdir(here)
    return code, err.getvalue()


# -- mutations -------------------------------------------------------------------------


def _paths(node, path=()):
    yield path
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, path + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, path + (i,))


def _get(data, path):
    for p in path:
        data = data[p]
    return data


def _free_form(path) -> bool:
    """Mappings whose keys the schema does not fix (ground nodes keep any attribute)."""
    return len(path) >= 2 and path[0] == "ground_nodes"


def _still_there(data, path, base) -> bool:
    """Is the bad value put at ``path`` still in the configuration, where the schema reads it?"""
    node = data
    for p in path:
        if isinstance(node, dict) and p in node or isinstance(node, list) and isinstance(p, int) and p < len(node):
            node = node[p]
        else:
            return False
    bad = isinstance(node, float) and math.isnan(node) or node == 1 or isinstance(node, str)
    # the sections above it must still be mappings and lists as in the example, or the error is theirs
    return bad and all(type(_get(data, path[:k])) is type(_get(base, path[:k])) for k in range(len(path))
                       if _resolves(base, path[:k]))


def _resolves(data, path) -> bool:
    try:
        _get(data, path)
        return True
    except (KeyError, IndexError, TypeError):
        return False


def mutate(rng: random.Random) -> tuple[bytes, bool]:
    """One mutated configuration file, and whether it is surely invalid (it must then exit 2)."""
    base = yaml.safe_load(rng.choice(EXAMPLES).read_text())
    data = copy.deepcopy(base)
    bad_at: list[tuple] = []  # where a surely invalid value was put (a later mutation may remove it)
    for _ in range(rng.choice([1, 1, 1, 2, 3])):
        paths = [p for p in _paths(data) if p]
        path = rng.choice(paths)
        parent, key = _get(data, path[:-1]), path[-1]
        kind = rng.choice(["value", "value", "value", "delete", "extra", "number", "deep", "plugin"])
        old = parent[key]
        if kind == "value":
            parent[key] = rng.choice(HOSTILE)
            if isinstance(old, (int, float)) and not isinstance(old, bool) and isinstance(parent[key], float) \
                    and math.isnan(parent[key]):
                bad_at.append(path)
        elif kind == "number":
            if isinstance(old, (int, float)) and not isinstance(old, bool):
                parent[key] = rng.choice([math.nan, math.inf, -math.inf, 1e300, -1e300, 1e7, 10**400 // 10**380,
                                          -old, old * 1e6, 0])
                if isinstance(parent[key], float) and math.isnan(parent[key]):
                    bad_at.append(path)
        elif kind == "delete":
            if isinstance(parent, dict):
                del parent[key]
            else:
                parent.pop(key)
        elif kind == "extra":
            target = old if isinstance(old, dict) else parent if isinstance(parent, dict) else None
            where = path if isinstance(old, dict) else path[:-1]
            if target is not None:
                extra_key = rng.choice(["speed", "x" * rng.choice([3, 5000]), "__class__", "1", "colour"])
                target[extra_key] = 1
                if not _free_form(where):
                    bad_at.append(where + (extra_key,))
        elif kind == "deep":
            nest: object = 1
            for _ in range(rng.choice([10, 40, 70])):  # deeper: as text below (the YAML writer recurses)
                nest = [nest] if rng.random() < 0.5 else {"k": nest}
            parent[key] = nest
        elif kind == "plugin":
            where = rng.choice([("algorithm", "name"), ("defaults", "driver")])
            section = data.get(where[0])
            if isinstance(section, dict):
                section[where[1]] = rng.choice([":", "builtins:print", "os:getcwd", "json:JSONDecoder", "nope:X",
                                                "os.path:join", "hail:HailError", "a" * 300])
                bad_at.append(where)
    surely_bad = any(_still_there(data, path, base) for path in bad_at)
    text = yaml.safe_dump(data, allow_unicode=True, width=1_000_000).encode()
    extra = rng.random()
    if extra < 0.05:  # a duplicate top-level key (a mutation may have deleted the first one)
        text += b"\nrun: {duration_s: 5}\n"
        surely_bad = surely_bad or "run" in data
    elif extra < 0.08:  # not UTF-8
        text = b"# \xff\xfe\n" + text
        surely_bad = True
    elif extra < 0.10:  # nested far past the bound
        text += b"\ndeep: " + b"[" * 3000 + b"]" * 3000 + b"\n"
        surely_bad = True
    elif extra < 0.12:  # an alias bomb
        text += b"\nbomb: &a [x, x, x, x, x, x, x, x, x, x]\n" + b"".join(
            f"b{i}: &{chr(98 + i)} [{', '.join([f'*{chr(97 + i)}'] * 10)}]\n".encode() for i in range(6))
        surely_bad = True
    return text, surely_bad


# -- one case ----------------------------------------------------------------------------


def _one_line_errors(stderr: str) -> bool:
    lines = stderr.strip().splitlines()
    return bool(lines) and all(line.startswith("hail: error: ") and len(line) <= MAX_LINE for line in lines)


def check_case(text: bytes, surely_bad: bool, folder: Path, process: bool = False) -> str | None:
    """None if the case behaves; else the kind of failure: traceback, wrong_exit, hang, accepted_bad."""
    f = folder / "case.yaml"
    f.write_bytes(text)
    run_args = ["run", str(f), "--duration", RUN_DURATION, "--no-log", "-q"]
    if process:  # through the real command, a process of its own
        hail = Path(sys.executable).with_name("hail")
        outcomes = []
        for argv in (["validate", str(f)], run_args):
            try:
                p = subprocess.run([str(hail), *argv], capture_output=True, text=True, timeout=CASE_BUDGET_S * 2,
                                   stdin=subprocess.DEVNULL, cwd=folder)
            except subprocess.TimeoutExpired:
                return "hang"
            outcomes.append((p.returncode, p.stderr + ("Traceback" if "Traceback" in p.stdout else "")))
    else:
        outcomes = [call(["validate", str(f)], folder)]
        if outcomes[0][0] == 0:
            outcomes.append(call(run_args, folder))
    (code, err) = outcomes[0]
    for c, e in outcomes:
        if c == "hang":
            return "hang"
        if c == "traceback" or "Traceback" in e:
            return "traceback"
    if code == 2:
        return None if _one_line_errors(err) else "wrong_exit"
    if code != 0:
        return "wrong_exit"
    if surely_bad:
        return "accepted_bad"
    run_code, run_err = outcomes[1]
    return None if run_code == 0 else "wrong_exit"  # valid, then the run must work


def campaign(examples: int, seed: int) -> dict:
    """Run ``examples`` mutated configurations (seeded); counts of each kind of failure."""
    counts = {"cases": 0, "tracebacks": 0, "wrong_exit": 0, "hangs": 0, "accepted_bad": 0}
    key = {"traceback": "tracebacks", "wrong_exit": "wrong_exit", "hang": "hangs", "accepted_bad": "accepted_bad"}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(examples):
            text, bad = mutate(random.Random(seed * 1_000_003 + i))
            failure = check_case(text, bad, Path(tmp))
            counts["cases"] += 1
            if failure:
                counts[key[failure]] += 1
    return counts


# -- in the suite -------------------------------------------------------------------------


@settings(max_examples=30, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(case_seed=st.integers(0, 2**32 - 1))
def test_mutated_configs_validate_then_run_or_exit_2(tmp_path, case_seed):
    text, bad = mutate(random.Random(case_seed))
    assert check_case(text, bad, tmp_path) is None, text[:2000]


def test_a_few_mutated_configs_through_the_real_command(tmp_path):
    for case_seed in (11, 12):  # one refused, one valid and run
        text, bad = mutate(random.Random(case_seed))
        assert check_case(text, bad, tmp_path, process=True) is None, text[:2000]


def test_the_campaign_counts_nothing_wrong():
    counts = campaign(5, seed=3)
    assert counts["cases"] == 5 and sum(counts.values()) == 5, counts
