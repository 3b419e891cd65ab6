"""The ``hail`` command, run as a user runs it: exit codes, one-line errors, summaries, and a clean stop on
SIGINT / SIGTERM during a real-time run."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
HAIL = ROOT / ".venv" / "bin" / "hail"
if not HAIL.exists():  # installed elsewhere: the console script beside this interpreter
    HAIL = Path(sys.executable).with_name("hail")
EXAMPLE = ROOT / "examples" / "patrol.yaml"
DATA = Path(__file__).resolve().parent / "data"
KINDS = ("states", "commands", "events", "variables")


def hail(*args, cwd: Path, timeout: float = 60, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([str(HAIL), *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL, env={**os.environ, **(env or {})})


def hail_in_process(*args, cwd: Path) -> subprocess.CompletedProcess:
    """``hail.cli.main`` called in this process, its exit code and output captured as a process's
    would be: for the many cases that differ only in the configuration's content (a process start
    costs about 0.4 s of imports; the process boundary itself is covered by ``hail(...)`` tests)."""
    import contextlib
    import io

    from hail.cli import main

    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main([str(a) for a in args])
            except SystemExit as exc:  # argparse
                code = exc.code
    finally:
        os.chdir(here)
    return subprocess.CompletedProcess(["hail", *map(str, args)], code, out.getvalue(), err.getvalue())


def assert_one_line_error(proc: subprocess.CompletedProcess, code: int = 2) -> str:
    assert proc.returncode == code, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("hail: error: ")
    return lines[0]


def write_yaml(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture
def example() -> dict:
    return yaml.safe_load(EXAMPLE.read_text())


# -- validate -----------------------------------------------------------------------


def test_validate_ok(tmp_path):
    proc = hail("validate", EXAMPLE, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"{EXAMPLE}: valid (3 vehicle(s) on sim, algorithm patrol, 900 s)"
    assert not list(tmp_path.iterdir())  # validating writes nothing


def test_validate_unknown_driver(tmp_path):
    line = assert_one_line_error(hail_in_process("validate", DATA / "unknown_driver.yaml", cwd=tmp_path))
    assert line == "hail: error: vehicles[1].driver: unknown driver 'simm' (expected one of: crazyflie, mavsdk, mock, sim)"


@pytest.mark.parametrize("mutate, fragment", [
    (lambda d: d["run"].pop("duration_s"), "run.duration_s: missing key"),
    (lambda d: d["run"].update(duration_s=-5), "run.duration_s: bad value -5"),
    (lambda d: d["world"]["origin"].update(lat_deg=100), "world.origin.lat_deg: bad value 100"),
    (lambda d: d["world"]["limits"].update(max_sped_m_s=3),
     "world.limits.max_sped_m_s: unknown key (expected one of: clip, max_speed_m_s, max_vertical_speed_m_s)"),
    (lambda d: d["algorithm"].update(name="patrl"), "algorithm.name: unknown algorithm 'patrl' (expected one of:"),
    (lambda d: d["algorithm"]["params"].update(speed_m_s=-1), "algorithm.params.speed_m_s: bad value -1"),
    (lambda d: d["vehicles"][0].update(options={"max_accel_m_s2": -1}), "vehicles[0].options.max_accel_m_s2"),
])
def test_validate_bad_values(tmp_path, example, mutate, fragment):
    mutate(example)
    line = assert_one_line_error(hail_in_process("validate", write_yaml(tmp_path / "bad.yaml", example), cwd=tmp_path))
    assert fragment in line


def test_validate_lists_every_error_one_line_each(tmp_path, example):
    example["run"]["duration_s"] = -5
    example["world"]["geofence"]["polygon"] = [[10 * math.cos(math.pi / 2 + k * 4 * math.pi / 5),
                                                 10 * math.sin(math.pi / 2 + k * 4 * math.pi / 5)] for k in range(5)]
    example["vehicles"][1]["driver"] = "simm"
    bad = write_yaml(tmp_path / "bad.yaml", example)
    for command in ("validate", "run"):  # the same list from both
        proc = hail(command, bad, cwd=tmp_path)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr and not proc.stdout
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 3, proc.stderr
        assert lines[0].startswith("hail: error: world.geofence.polygon: edges 0-1 and 2-3 cross (expected a simple "
                                   "polygon")
        assert lines[1].startswith("hail: error: run.duration_s: bad value -5 (expected ")
        assert lines[2] == ("hail: error: vehicles[1].driver: unknown driver 'simm' "
                            "(expected one of: crazyflie, mavsdk, mock, sim)")
        assert not any("more error" in line for line in lines)


@pytest.mark.parametrize("polygon, rule", [
    ([[0, 0], [0, 0], [0, 0]], "world.geofence.polygon: vertices 0 and 1 are the same point (0, 0)"),
    ([[0, 0], [5, 0], [10, 0]], "world.geofence.polygon: has zero area"),
])
def test_validate_names_the_rule_a_degenerate_fence_breaks(tmp_path, example, polygon, rule):
    example["world"]["geofence"]["polygon"] = polygon
    line = assert_one_line_error(hail_in_process("validate", write_yaml(tmp_path / "bad.yaml", example), cwd=tmp_path))
    assert line.startswith(f"hail: error: {rule}")


def test_validate_invalid_yaml(tmp_path):
    line = assert_one_line_error(hail_in_process("validate", DATA / "invalid_yaml.yaml", cwd=tmp_path))
    assert "is not valid YAML at line 6" in line


def test_validate_non_mapping_and_missing_files(tmp_path):
    line = assert_one_line_error(hail_in_process("validate", DATA / "not_a_mapping.yaml", cwd=tmp_path))
    assert "must be a mapping" in line
    line = assert_one_line_error(hail_in_process("validate", tmp_path / "nope.yaml", cwd=tmp_path))
    assert "cannot read" in line and "nope.yaml" in line


def test_run_bad_file_with_overrides_is_still_a_config_error(tmp_path):
    line = assert_one_line_error(hail_in_process("run", DATA / "not_a_mapping.yaml", "--driver", "mock", cwd=tmp_path))
    assert "must be a mapping" in line
    f = tmp_path / "run_is_a_number.yaml"
    f.write_text("run: 5\nvehicles: [{id: a}]\nalgorithm: {name: patrol}\n")
    line = assert_one_line_error(hail_in_process("run", f, "--duration", "3", cwd=tmp_path))
    assert "hail: error: run: " in line


def test_usage_errors_exit_2(tmp_path):
    proc = hail_in_process(cwd=tmp_path)
    assert proc.returncode == 2 and "usage: hail" in proc.stderr and "Traceback" not in proc.stderr
    proc = hail_in_process("run", EXAMPLE, "--log-format", "xml", cwd=tmp_path)
    assert proc.returncode == 2 and "invalid choice" in proc.stderr
    proc = hail_in_process("run", EXAMPLE, "--duration", "soon", cwd=tmp_path)
    assert proc.returncode == 2 and "invalid float value" in proc.stderr
    line = assert_one_line_error(hail_in_process("run", EXAMPLE, "--driver", "simm", cwd=tmp_path))
    assert line == "hail: error: defaults.driver: unknown driver 'simm' (expected one of: crazyflie, mavsdk, mock, sim)"


# -- drivers ----------------------------------------------------------------------------


def test_drivers_lists_sim_and_mock_with_capabilities(tmp_path):
    proc = hail("drivers", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    by_name = {line.split()[0]: line for line in lines if line and not line.startswith(" ")}
    assert {"sim", "mock"} <= set(by_name)
    for name in ("sim", "mock"):
        assert "virtual;" in by_name[name]
        caps = by_name[name].split("virtual;")[1].strip().split(",")
        assert caps == ["arm", "goto", "hold", "land", "takeoff", "velocity"]
    assert "pure-kinematic simulator" in proc.stdout and "test double" in proc.stdout


# -- run ------------------------------------------------------------------------------------


def test_run_example_prints_the_summary(tmp_path):
    log = tmp_path / "log"
    wall0 = time.perf_counter()
    proc = hail("run", EXAMPLE, "--log-dir", log, cwd=tmp_path)
    print(f"hail run (900 s virtual) took {time.perf_counter() - wall0:.2f} s wall including start-up")
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    out = proc.stdout
    assert out.startswith("run: patrol on 3 vehicle(s), stopped by duration, 900.0 s virtual time in ")
    for vid in ("ferry1", "ferry2", "ferry3"):
        assert f"  {vid}: " in out and "0 rejected" in out
    assert '  arrivals: {"ferry1": 51, "ferry2": 50, "ferry3": 50}' in out
    assert "  total_arrivals: 151" in out
    assert f"  log: {log}" in out
    for kind in KINDS:
        lines = (log / f"{kind}.jsonl").read_text().splitlines()
        assert lines and all(json.loads(line) for line in lines)


def test_run_driver_mock(tmp_path):
    proc = hail("run", EXAMPLE, "--driver", "mock", "--log-dir", tmp_path / "log", "--duration", "300",
                cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "stopped by duration, 300.0 s virtual time" in proc.stdout
    total = int(proc.stdout.split("total_arrivals:")[1].split()[0])
    assert total > 0
    assert (tmp_path / "log" / "commands.jsonl").is_file()


def test_run_csv_log_and_overrides(tmp_path):
    proc = hail("run", EXAMPLE, "--log-dir", tmp_path / "log", "--log-format", "csv", "--duration", "120",
                "--seed", "3", "-q", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "120.0 s virtual time" in proc.stdout
    assert proc.stderr == ""  # -q: no progress display
    for kind in KINDS:
        assert (tmp_path / "log" / f"{kind}.csv").read_text().splitlines()[0].startswith("t,")
        assert not (tmp_path / "log" / f"{kind}.jsonl").exists()


def test_run_default_log_dir_is_under_runs(tmp_path):
    proc = hail("run", EXAMPLE, "--duration", "30", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    runs = list((tmp_path / "runs").iterdir())
    assert len(runs) == 1 and runs[0].name.startswith("patrol-")
    assert (runs[0] / "states.jsonl").is_file()
    assert f"log: {Path('runs') / runs[0].name}" in proc.stdout


def test_run_no_log(tmp_path):
    proc = hail("run", EXAMPLE, "--duration", "30", "--no-log", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert not list(tmp_path.iterdir()) and "log:" not in proc.stdout


def test_failed_run_exits_1(tmp_path, example):
    (tmp_path / "failing_algo.py").write_text(textwrap.dedent("""
        from hail import Algorithm, clock

        class Failing(Algorithm):
            async def run(self, ctx):
                await clock.sleep(3)
                raise ValueError("no such waypoint")
    """))
    example["algorithm"] = {"name": "failing_algo:Failing"}
    cfg = write_yaml(tmp_path / "failing.yaml", example)
    proc = hail("run", cfg, "--log-dir", tmp_path / "log", cwd=tmp_path, env={"PYTHONPATH": str(tmp_path)})
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "stopped by error" in proc.stdout
    assert "error: ValueError: no such waypoint" in proc.stdout
    last = {}
    for line in (tmp_path / "log" / "commands.jsonl").read_text().splitlines():
        c = json.loads(line)
        last[c["vehicle"]] = c["command"]
    assert set(last.values()) == {"hold"}


# -- stopping a real-time run -------------------------------------------------------------


def real_time_config(tmp_path: Path, example: dict) -> Path:
    example["run"].update(clock="real", duration_s=120)
    example["defaults"]["driver"] = "sim"
    return write_yaml(tmp_path / "realtime.yaml", example)


@pytest.mark.slow  # a real-time run in a process of its own
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_stops_a_real_time_run_cleanly(tmp_path, example, sig):
    cfg = real_time_config(tmp_path, example)
    log = tmp_path / "log"
    proc = subprocess.Popen([str(HAIL), "run", str(cfg), "--log-dir", str(log)], cwd=tmp_path,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 20
        while not (log / "states.jsonl").exists():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no states file"
            time.sleep(0.05)
        time.sleep(1.5)  # let it fly: the first vehicles are climbing
        assert proc.poll() is None, "the run ended on its own"
        sent = time.monotonic()
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=15)
        stop_s = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    print(f"stopped {stop_s:.2f} s after {sig.name}")
    assert proc.returncode == 130, (proc.returncode, out, err)
    assert stop_s < 5.0
    assert "Traceback" not in err
    assert "stopped by interrupt" in out and "real time" in out
    assert f"log: {log}" in out
    records = {}
    for kind in KINDS:
        path = log / f"{kind}.jsonl"
        text = path.read_text()
        assert text == "" or text.endswith("\n"), kind  # no half-written last line
        records[kind] = [json.loads(line) for line in text.splitlines()]  # every line parses
    assert records["states"] and records["commands"]
    last = {}
    for c in records["commands"]:
        last[c["vehicle"]] = c
    assert set(last) == {"ferry1", "ferry2", "ferry3"}
    assert all(c["command"] == "hold" and c["accepted"] for c in last.values()), last
    assert max(c["t"] for c in last.values()) < 60  # stopped long before the configured 120 s


# -- hostile input: exit 2 with one short line per error, before anything flies -------------


@pytest.mark.parametrize("args, fragment", [
    (["--log-dir", ""], "--log-dir: is empty"),
    (["--log-dir", "{file}/log"], "run.log.dir: cannot write the run log"),
    (["--log-dir", "{file}"], "run.log.dir: cannot write the run log"),
    (["--log-dir", "/proc/hail-log"], "run.log.dir: cannot write the run log"),
    (["--seed", "-1"], "run.seed: bad value -1"),
    (["--duration", "inf"], "run.duration_s: bad value inf"),
    (["--duration", "nan"], "run.duration_s: bad value nan"),
])
def test_run_refuses_bad_flags_with_exit_2(tmp_path, args, fragment):
    (tmp_path / "f").write_text("x")
    args = [a.format(file=tmp_path / "f") for a in args]
    line = assert_one_line_error(hail_in_process("run", EXAMPLE, "--duration", "5", *args, cwd=tmp_path))
    assert fragment in line


@pytest.mark.parametrize("name", [":", "builtins:print", "json:JSONDecoder", "os:getcwd"])
def test_a_plugin_path_that_is_no_plugin_is_exit_2_from_validate_and_run(tmp_path, example, name):
    example["algorithm"]["name"] = name
    bad = write_yaml(tmp_path / "bad.yaml", example)
    for command in ("validate", "run"):
        assert "algorithm.name" in assert_one_line_error(hail_in_process(command, bad, cwd=tmp_path))
    example["algorithm"]["name"] = "patrol"
    example["defaults"]["driver"] = name
    assert "defaults.driver" in assert_one_line_error(
        hail_in_process("validate", write_yaml(tmp_path / "bad.yaml", example), cwd=tmp_path))


def test_a_huge_key_is_cut_in_the_error_line(tmp_path, example):
    example["world"]["x" * 100_000] = 1
    line = assert_one_line_error(hail_in_process("validate", write_yaml(tmp_path / "bad.yaml", example),
                                                 cwd=tmp_path))
    assert len(line) <= 420 and "unknown key" in line


def test_many_errors_are_counted_past_fifty_lines(tmp_path, example):
    example["vehicles"] = [{"id": f"v{i}", "start": [0, 0, 0], "speed": 1} for i in range(80)]
    proc = hail_in_process("validate", write_yaml(tmp_path / "bad.yaml", example), cwd=tmp_path)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 51 and lines[-1] == "hail: error: ... and 30 more errors"


def test_an_alias_bomb_is_one_short_line(tmp_path):
    from test_config import ALIAS_BOMB

    bomb = tmp_path / "bomb.yaml"
    bomb.write_text(ALIAS_BOMB)
    line = assert_one_line_error(hail("validate", bomb, cwd=tmp_path))
    assert "expands to more than 100,000 values" in line and len(line) < 300


def test_runs_of_one_config_in_the_same_second_get_their_own_folders(tmp_path, monkeypatch):
    import hail.cli as cli

    class Frozen(cli.datetime):
        @classmethod
        def now(cls, tz=None):
            return cli.datetime(2026, 1, 1, 0, 0, 0)

    monkeypatch.setattr(cli, "datetime", Frozen)
    for _ in range(2):
        assert hail_in_process("run", EXAMPLE, "--duration", "5", "-q", cwd=tmp_path).returncode == 0
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["patrol-20260101-000000",
                                                                     "patrol-20260101-000000-2"]
