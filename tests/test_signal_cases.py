"""SIGINT and SIGTERM, once or twice, at random moments (the stop phase included), against real
``hail run`` processes on a real-time simulator config: never a traceback, exit 130, no hang, the
log complete. ``campaign_signals`` runs such cases and counts what went wrong."""

from __future__ import annotations

import json
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
import yaml

pytestmark = pytest.mark.slow  # real-time runs in processes of their own

ROOT = Path(__file__).resolve().parents[1]
HAIL = ROOT / ".venv" / "bin" / "hail"
if not HAIL.exists():
    HAIL = Path(sys.executable).with_name("hail")
EXAMPLE = ROOT / "examples" / "patrol.yaml"
KINDS = ("states", "commands", "events", "variables")
HANG_S = 40.0  # well past the stop phase a second signal cuts short


def real_time_config(folder: Path, on_stop: str) -> Path:
    cfg = yaml.safe_load(EXAMPLE.read_text())
    cfg["run"].update(clock="real", duration_s=120, on_stop=on_stop)
    cfg["defaults"]["driver"] = "sim"
    path = folder / "realtime.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def signal_case(folder: Path, signals: list[signal.Signals], delays_s: list[float], on_stop: str = "land") -> dict:
    """One ``hail run``; ``signals[i]`` sent ``delays_s[i]`` after the previous one (the first after the
    log appeared). Returns what happened: exit code, traceback, hang, whether the log is complete."""
    cfg = real_time_config(folder, on_stop)
    log = folder / "log"
    proc = subprocess.Popen([str(HAIL), "run", str(cfg), "--log-dir", str(log)], cwd=folder,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    hung = False
    try:
        deadline = time.monotonic() + 20
        while not (log / "states.jsonl").exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        for sig, delay_s in zip(signals, delays_s):
            time.sleep(delay_s)
            if proc.poll() is None:
                proc.send_signal(sig)
        try:
            out, err = proc.communicate(timeout=HANG_S)
        except subprocess.TimeoutExpired:
            hung = True
            proc.kill()
            out, err = proc.communicate()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return {"returncode": proc.returncode, "traceback": "Traceback" in err, "hung": hung,
            "log_complete": log_complete(log), "stdout": out, "stderr": err}


def log_complete(log: Path) -> bool:
    """Every log file there, ending on a whole line, every line JSON, and commands recorded."""
    try:
        texts = {kind: (log / f"{kind}.jsonl").read_text() for kind in KINDS}
        for text in texts.values():
            if text and not text.endswith("\n"):
                return False
            [json.loads(line) for line in text.splitlines()]
    except (OSError, ValueError):
        return False
    return bool(texts["states"]) and bool(texts["commands"])


def campaign_signals(cases: int, seed: int) -> dict:
    """Run ``cases`` random signal cases; counts of cases, tracebacks, wrong exit codes, hangs, lost logs."""
    rng = random.Random(seed)
    counts = {"cases": 0, "tracebacks": 0, "wrong_exit": 0, "hangs": 0, "lost_logs": 0}
    for _ in range(cases):
        n = rng.choice([1, 2])
        signals = [rng.choice([signal.SIGINT, signal.SIGTERM]) for _ in range(n)]
        # the first while flying; a second soon after, often inside the stop phase
        delays_s = [rng.uniform(0.0, 3.0)] + [rng.uniform(0.0, 2.0) for _ in range(n - 1)]
        with tempfile.TemporaryDirectory() as tmp:
            out = signal_case(Path(tmp), signals, delays_s, rng.choice(["land", "hold"]))
        counts["cases"] += 1
        counts["tracebacks"] += out["traceback"]
        counts["hangs"] += out["hung"]
        counts["wrong_exit"] += out["returncode"] != 130
        counts["lost_logs"] += not out["log_complete"]
    return counts


@pytest.mark.parametrize("second", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_second_signal_during_the_landing_stop_phase_keeps_the_log(tmp_path, second):
    out = signal_case(tmp_path, [signal.SIGTERM, second], [1.5, 0.7], on_stop="land")
    assert not out["hung"] and not out["traceback"], out["stderr"]
    assert out["returncode"] == 130, (out["returncode"], out["stderr"])
    assert out["log_complete"]
    commands = [json.loads(line) for line in (tmp_path / "log" / "commands.jsonl").read_text().splitlines()]
    assert any(c["command"] == "land" for c in commands)  # the stop phase had begun


def test_a_small_signal_campaign_is_clean():
    counts = campaign_signals(3, seed=1)
    assert counts == {"cases": 3, "tracebacks": 0, "wrong_exit": 0, "hangs": 0, "lost_logs": 0}
