"""Small helpers shared by the benchmark scripts (not a test; nothing here asserts on timing)."""

from __future__ import annotations

import argparse
import os
import platform
import re
import shutil
import signal
import statistics
import subprocess
import sys

NOISE_NOTE = ("note: these machines are shared and noisy; read the figures as ratios from one run, "
              "not as absolute numbers.")


def parse_args(description: str) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--quick", action="store_true", help="a fast smoke run (smaller N, fewer repeats)")
    return p.parse_args()


def print_header(title: str) -> None:
    cpus = os.cpu_count()
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        usable = cpus
    print(title)
    print(f"python {platform.python_version()} ({platform.python_implementation()}) on {platform.machine()}, "
          f"{platform.system()} {platform.release()}; cpu_count {cpus} (usable {usable})")
    print(NOISE_NOTE)
    print()


def median(xs) -> float:
    return statistics.median(xs)


def flush() -> None:
    sys.stdout.flush()


def stop_process(proc: subprocess.Popen, timeout_s: float = 10.0) -> None:
    """SIGINT (a clean stop: an emulator closes its sockets), then kill if it does not exit in time."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def callgrind_count(script: str, *args: str) -> tuple[int, str]:
    """(instructions, stdout) of ``python script args`` under ``valgrind --tool=callgrind``.

    A count other load on the machine does not move, once what varies from run to run is fixed: the
    hash seed (hash order moves a count by about 1 %), the addresses where ``setarch`` is (sets and
    dicts ordered by ``id``), and OpenBLAS's threads (numpy's; under valgrind their spinning moved a
    count by up to 6 %)."""
    if shutil.which("valgrind") is None:
        raise SystemExit("valgrind is not installed (Debian: apt-get install valgrind)")
    cmd = ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null", sys.executable, script, *args]
    if shutil.which("setarch"):
        cmd = ["setarch", platform.machine(), "-R", *cmd]
    env = {**os.environ, "PYTHONHASHSEED": "0", "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    out = subprocess.run(cmd, capture_output=True, text=True, env=env)
    collected = re.search(r"Collected : (\d+)", out.stderr)
    if out.returncode != 0 or collected is None:
        raise SystemExit(f"callgrind gave no count for {script} {' '.join(args)}:\n{out.stdout[-1000:]}"
                         f"{out.stderr[-2000:]}")
    return int(collected.group(1)), out.stdout
