"""``hail experiment stigmergy``: options and presets, the JSON report and its values against the
paper and the analysis, polygons, errors, the plot, progress, and workers giving the same numbers."""

from __future__ import annotations

import io
import json
import math
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from hail_algorithms.experiments.stigmergy import experiment, presets, report

ROOT = Path(__file__).resolve().parents[1]
HAIL = Path(sys.executable).with_name("hail")


def run_main(capsys, *argv):
    code = experiment.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def run_json(capsys, *argv):
    code, out, err = run_main(capsys, *argv, "--json")
    assert code == 0, err
    return json.loads(out), err


def eq3(perimeter, n, s_min, s_max, decay):
    """Eq. (3), written out here independently of analysis.py."""
    if perimeter / (n * decay) > s_max:
        return s_max
    return (s_min + math.sqrt(s_min ** 2 + 4 * perimeter * (s_max - s_min) / (n * decay))) / 2


def resolve(*argv):
    return experiment.resolve(experiment.build_parser().parse_args(list(argv)))


# -- options and presets -----------------------------------------------------------------


def test_presets_carry_the_papers_parameters_from_the_packaged_copy():
    copy = Path(presets.__file__).with_name("tables.json")
    tables = json.loads(copy.read_text())
    assert presets.load_tables() == tables
    assert set(tables) >= {"table1_stigmergy_simulation", "table2_stigmergy_emulation"}
    p = presets.preset("table1-n2")
    assert p.options == {"ferries": 2, "s_min": 0.1, "s_max": 0.5, "decay": 45.0, "side": 6.0, "polygon": None,
                         "duration": 900.0, "runs": 1000, "profile": "ideal", "contact_range": None,
                         "start": "perimeter", "near_m": None}
    assert p.paper["separation"] == {"mean": 12.0, "sd": 0.01, "calc": 12.0}
    assert p.units["time"] == "steps"
    q = presets.preset("table2-n3")
    assert q.options["side"] == 5000.0 and q.options["duration"] == 1800.0 and q.options["runs"] == 5
    assert q.options["contact_range"] == 50.0 and q.options["start"] == "near_user" and q.options["near_m"] == 100.0
    assert q.options["profile"] == "emulation"
    assert (q.options["s_min"], q.options["s_max"], q.options["decay"]) == (47.3, 91.5, 271.0)
    assert q.paper["service_time"] == {"mean": 108.0, "sd": 1.9, "calc": 103.8}
    assert "separation" not in presets.preset("table1-n1").paper
    assert tuple(presets.presets()) == presets.PRESET_NAMES
    # the code reads its own copy, never the shared folder
    for name in ("experiment.py", "presets.py", "report.py", "plot.py"):
        assert "shared" not in (ROOT / "algorithms" / "experiments" / "stigmergy" / name).read_text()


def test_the_experiment_lives_beside_the_algorithm_not_in_it():
    from hail import registry
    from hail_algorithms import stigmergy

    algorithm_dir = Path(stigmergy.__file__).parent
    harness = {"experiment.py", "report.py", "presets.py", "scenarios.py", "profiles.py", "plot.py", "tables.json"}
    assert not harness & {p.name for p in algorithm_dir.iterdir()}
    assert harness <= {p.name for p in Path(experiment.__file__).parent.iterdir()}
    assert registry.load(registry.EXPERIMENTS, "stigmergy") is experiment.main


def test_a_scenario_refuses_users_that_are_not_a_convex_polygon():
    from hail_algorithms.experiments.stigmergy.scenarios import route_problem, scenario_config

    common = dict(ferries=2, s_min=0.1, s_max=0.5, decay_s=45.0, duration_s=10.0, seed=1)
    with pytest.raises(ValueError, match="polygon is not convex"):
        scenario_config(polygon=[(0, 0), (4, 0), (1, 1), (0, 4)], **common)
    with pytest.raises(ValueError, match="polygon edges 0-1 and 2-3 cross"):
        scenario_config(polygon=[(0, 0), (4, 4), (4, 0), (0, 4)], **common)
    assert route_problem([(0, 0), (3, 0), (6, 0), (6, 6), (0, 6)]) is None  # a user mid-edge: still convex
    assert scenario_config(polygon=[(0, 0), (6, 0), (6, 6)], **common)["ground_nodes"][2]["position"] == [6, 6, 0]


def test_explicit_options_override_the_preset():
    s, pre, over = resolve("--preset", "table2-n2", "--profile", "ideal", "--runs", "2")
    assert pre.name == "table2-n2"
    assert s["profile"] == "ideal" and s["runs"] == 2
    assert (s["ferries"], s["s_min"], s["s_max"], s["decay"]) == (2, 57.7, 97.5, 130.0)
    assert s["contact_range"] == 50.0 and s["start"] == "near_user" and s["near_m"] == 100.0
    assert s["polygon"] == [(0.0, 0.0), (5000.0, 0.0), (5000.0, 5000.0), (0.0, 5000.0)]
    assert over == ["--runs", "--profile"]

    s, _, over = resolve("--preset", "table1-n1", "--ferries", "1", "--polygon", "0,0;4,0;4,3")
    assert over == ["--polygon"]  # equal to the preset's value is no override; a polygon replaces the square
    assert s["side"] is None and s["polygon"] == [(0.0, 0.0), (4.0, 0.0), (4.0, 3.0)]

    s, pre, over = resolve("--ferries", "3", "--s-min", "1", "--s-max", "2", "--decay", "10", "--side", "8")
    assert pre is None and over == []
    assert s["polygon"] == [(0.0, 0.0), (8.0, 0.0), (8.0, 8.0), (0.0, 8.0)]
    assert (s["duration"], s["runs"], s["seed"], s["profile"], s["start"]) == (900.0, 100, 1, "ideal", "perimeter")
    assert s["contact_range"] is None


def test_the_preset_value_applies_when_not_given(capsys):
    rep, _ = run_json(capsys, "--preset", "table2-n3", "--runs", "1", "--duration", "300", "--workers", "1")
    p = rep["parameters"]
    assert (p["ferries"], p["s_min"], p["s_max"], p["decay"]) == (3, 47.3, 91.5, 271.0)
    assert p["perimeter"] == 20000.0 and p["contact_range"] == 50.0 and p["profile"] == "emulation"
    assert p["duration"] == 300.0 and p["runs"] == 1 and rep["units"] == presets.SI_UNITS
    assert rep["preset"]["name"] == "table2-n3" and sorted(rep["preset"]["overridden"]) == ["--duration", "--runs"]


# -- the report and its values -----------------------------------------------------------


def test_table1_n2_matches_the_paper_and_the_analysis(capsys):
    rep, _ = run_json(capsys, "--preset", "table1-n2", "--runs", "20", "--workers", "1")
    assert rep["schema"] == report.SCHEMA and rep["experiment"] == "stigmergy" and rep["runs"] == 20
    m = rep["metrics"]
    assert list(m) == ["separation", "final_speed", "service_time", "dissemination_time", "convergence_time",
                       "speed_convergence_time"]
    for entry in m.values():
        assert set(entry) >= {"unit", "mean", "sd", "n", "sd_over", "calculated", "paper"}
    # the checks
    assert abs(m["final_speed"]["mean"] - 0.38) <= 0.01
    assert abs(m["separation"]["mean"] - 12.0) <= 0.1
    assert abs(m["dissemination_time"]["mean"] - 64.08) <= 1.5
    # the paper's values, as printed, and the calculated values, eqs. (3) and (4) with P = 24
    assert m["final_speed"]["paper"] == {"mean": 0.38, "sd": 0.01, "calc": 0.38}
    assert m["dissemination_time"]["paper"] == {"mean": 64.08, "sd": 9.30, "calc": 63.09}
    assert m["service_time"]["paper"] is None and m["convergence_time"]["paper"] is None
    s = eq3(24, 2, 0.1, 0.5, 45)
    assert m["final_speed"]["calculated"] == pytest.approx(s)
    assert m["separation"]["calculated"] == pytest.approx(12.0)
    assert m["service_time"]["calculated"] == pytest.approx(12 / s)
    assert m["dissemination_time"]["calculated"] == pytest.approx((3 * 6 + 12 / 2) / s)
    assert rep["predicted"]["final_speed"] == pytest.approx(s)
    # units of Table I, and how each sd is taken
    assert (m["final_speed"]["unit"], m["separation"]["unit"], m["dissemination_time"]["unit"]) == \
        ("units/step", "units", "steps")
    assert m["final_speed"]["n"] == 20 and m["final_speed"]["sd_over"] == "runs"
    assert m["final_speed"]["sd"] <= 0.01 and m["separation"]["sd"] <= 0.01
    assert m["dissemination_time"]["sd_over"] == "packets pooled across runs"
    # At steady state the packets completed in the last 90 steps are those generated in 90 steps by 4 users,
    # give or take the delivery batch (one service interval of one origin) each end of the window cuts.
    assert m["dissemination_time"]["n"] == pytest.approx(20 * 4 * 90, rel=0.03)
    assert m["dissemination_time"]["sd"] == pytest.approx(9.30, abs=1.0)  # mostly the wait for pickup
    assert rep["waiting_sd"] == pytest.approx(12 / s / math.sqrt(12))
    assert m["service_time"]["mean"] == pytest.approx(12 / s, rel=0.01)
    # Every run's speeds settle, on average within 300 steps as the paper says of Table I's two ferries.
    assert m["speed_convergence_time"]["n"] == 20
    assert m["speed_convergence_time"]["mean"] < 300


def test_single_ferry_runs_at_s_max_and_its_spread_is_the_wait(capsys):
    rep, _ = run_json(capsys, "--preset", "table1-n1", "--runs", "4", "--workers", "1")
    m = rep["metrics"]
    assert "separation" not in m
    assert m["final_speed"]["mean"] == pytest.approx(0.5) and m["final_speed"]["sd"] == pytest.approx(0, abs=1e-12)
    assert m["dissemination_time"]["mean"] == pytest.approx(60.0, abs=1.5)
    assert m["dissemination_time"]["sd"] == pytest.approx(48 / math.sqrt(12), abs=1.0)  # (P/s)/sqrt(12)


def test_run_level_and_pooled_statistics():
    summaries = [{"final_speed": 1.0, "separation": 2.0, "service_time": None, "dissemination_times": [1.0, 2.0, 3.0],
                  "convergence_time": 10.0, "speed_convergence_time": 5.0},
                 {"final_speed": 3.0, "separation": 4.0, "service_time": 7.0, "dissemination_times": [5.0],
                  "convergence_time": None, "speed_convergence_time": 6.0}]
    rep = report.build({"ferries": 2}, presets.SI_UNITS, summaries,
                       {"separation": 3.0, "final_speed": 2.0, "service_time": 1.5, "dissemination_time": 4.0})
    m = rep["metrics"]
    assert m["final_speed"] == {**m["final_speed"], "mean": 2.0, "sd": pytest.approx(math.sqrt(2)), "n": 2}
    assert m["service_time"]["mean"] == 7.0 and m["service_time"]["sd"] is None and m["service_time"]["n"] == 1
    d = m["dissemination_time"]  # pooled: the four packets, not the two run means
    assert d["n"] == 4 and d["mean"] == pytest.approx(2.75)
    assert d["sd"] == pytest.approx(math.sqrt(((1.75 ** 2) + 0.75 ** 2 + 0.25 ** 2 + 2.25 ** 2) / 3))
    assert m["convergence_time"]["n"] == 1 and m["convergence_time"]["calculated"] is None
    assert m["separation"]["calculated"] == 3.0
    single = report.build({"ferries": 1}, presets.SI_UNITS, summaries, {})
    assert "separation" not in single["metrics"]


def test_table_shows_paper_calculated_and_measured_with_units(capsys):
    code, out, err = run_main(capsys, "--preset", "table2-n2", "--runs", "2", "--workers", "1")
    assert code == 0, err
    rows = {line.split("  ")[0]: line for line in out.splitlines()}
    assert "92.9 ± 0.8" in rows["final speed"] and "91.25" in rows["final speed"] and " m/s " in rows["final speed"]
    assert "115.5 ± 3.5" in rows["service time"] and "109.6" in rows["service time"]
    assert "233.3 ± 34.7" in rows["dissemination time"] and "219.2" in rows["dissemination time"]
    assert " s " in rows["dissemination time"]
    assert "separation" in rows and "time to convergence" in rows
    assert "pooled across runs" in out and "sd over the 2 run values" in out
    assert "preset table2-n2" in out and "profile emulation" in out
    assert "2/2 runs" in err  # progress on stderr for a sweep


def test_polygon_final_speed_follows_eq3_for_its_perimeter(capsys):
    pts = [(0, 0), (10, 0), (12, 6), (4, 9), (-2, 5)]  # convex, not a square
    perimeter = sum(math.dist(pts[i], pts[(i + 1) % 5]) for i in range(5))
    rep, _ = run_json(capsys, "--polygon=" + ";".join(f"{x},{y}" for x, y in pts), "--ferries", "2",
                      "--s-min", "0.1", "--s-max", "0.5", "--decay", "60", "--runs", "3", "--workers", "1")
    assert rep["parameters"]["polygon"] == [list(map(float, p)) for p in pts]
    assert rep["parameters"]["perimeter"] == pytest.approx(perimeter)
    expected = eq3(perimeter, 2, 0.1, 0.5, 60)
    assert expected < 0.5  # the uncapped branch of eq. (3)
    assert rep["metrics"]["final_speed"]["mean"] == pytest.approx(expected, rel=0.01)
    assert rep["metrics"]["separation"]["mean"] == pytest.approx(perimeter / 2, rel=0.01)


# -- errors ------------------------------------------------------------------------------

STAR = ";".join(f"{math.cos(2 * math.pi * k / 5):.6f},{math.sin(2 * math.pi * k / 5):.6f}" for k in (0, 2, 4, 1, 3))


@pytest.mark.parametrize("argv, says", [
    ([], "--ferries, --s-min, --s-max, --decay are required"),
    (["--preset", "table1-n2", "--s-min", "0.6"], "--s-min (0.6) must not exceed --s-max (0.5)"),
    (["--ferries", "2", "--s-min", "0.3", "--s-max", "0.2", "--decay", "5"], "must not exceed"),
    (["--preset", "table1-n2", "--polygon", "0,0;1,0"], "at least 3 points"),
    (["--preset", "table1-n2", "--polygon", "0,0;4,0;1,1;0,4"], "not convex"),
    (["--preset", "table1-n2", "--polygon", STAR], "edges 0-1 and 2-3 cross"),  # same turn everywhere: a star
    (["--preset", "table1-n2", "--polygon", "0,0;1,1;2,2"], "has zero area"),
    (["--preset", "table1-n2", "--polygon", "0,0;4,0;0,0;0,4"], "vertices 0 and 2 are the same point"),
    (["--preset", "table1-n2", "--polygon", "0,0;x,1;2,2"], "not a point"),
    (["--preset", "table1-n2", "--runs", "0"], "--runs"),
    (["--preset", "table1-n2", "--decay", "-3"], "--decay"),
    (["--preset", "table1-n2", "--workers", "two"], "--workers"),
    (["--preset", "table1-n2", "--profile", "fast"], "--profile"),
    (["--preset", "table9-n1"], "--preset"),
    (["--preset", "table1-n2", "--side", "3", "--polygon", "0,0;1,0;0,1"], "not allowed"),
    (["--preset", "table1-n2", "--near-m", "5"], "--start near_user"),
    (["--preset", "table1-n2", "--frobnicate"], "unrecognized"),
    # work bounded: each of these overflowed, ran out of memory or never finished
    (["--preset", "table1-n2", "--polygon=0,0;1e200,0;0,1e200"], "farther than 1e+06 from the origin"),
    (["--preset", "table1-n2", "--ferries", str(10**18)], "--ferries: 1000000000000000000 must be <= 100"),
    (["--preset", "table1-n2", "--ferries", "1000000"], "must be <= 100"),
    (["--preset", "table1-n2", "--polygon=0,0;1e-12,0;0,1e-12"], "has an edge of 1e-12"),
    (["--preset", "table1-n2", "--side", "1e-300"], "--side: 1e-300 must be >= 0.001"),
    (["--preset", "table1-n2", "--contact-range", "1e9"], "--contact-range: 1e9 must be <= 1e+06"),
    (["--preset", "table1-n2", "--contact-range", "3"], "--contact-range (3) must be below half the shortest edge"),
    (["--preset", "table1-n2", "--duration", "1e7", "--ferries", "100"], "user visits"),
    (["--preset", "table1-n2", "--runs", "1" + "0" * 5000], "is not an integer"),
    (["--preset", "table1-n2", "--seed", str(2**64)], "--seed"),
])
def test_bad_options_exit_2_with_one_line(capsys, argv, says):
    code, out, err = run_main(capsys, *argv)
    assert code == 2
    assert out == ""
    assert err.startswith("hail: error: ") and err.count("\n") == 1 and "Traceback" not in err
    assert says in err


def test_the_hail_command_dispatches_and_fails_cleanly():
    bad = subprocess.run([str(HAIL), "experiment", "stigmergy", "--preset", "table1-n2", "--polygon", "0,0;2,2;4,4;9"],
                         capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode == 2 and bad.stdout == ""
    assert bad.stderr.startswith("hail: error: argument --polygon") and bad.stderr.count("\n") == 1
    ok = subprocess.run([str(HAIL), "experiment", "stigmergy", "--preset", "table1-n2", "--runs", "2",
                         "--duration", "200", "--workers", "1"], capture_output=True, text=True, cwd=ROOT)
    assert ok.returncode == 0, ok.stderr
    assert "0.38 ± 0.01" in ok.stdout and "units/step" in ok.stdout


@pytest.mark.parametrize("failed, says", [
    (SimpleNamespace(stopped_by="error", error="DriverError: link lost", algorithm={}), "DriverError: link lost"),
    (SimpleNamespace(stopped_by="duration", error=None, algorithm={"stopped": {"ferry2": "goto: OUT_OF_BOUNDS: x"}}),
     "ferry2 stopped: goto: OUT_OF_BOUNDS: x"),  # one ferry gave up: the run is not a two-ferry run
])
def test_a_failed_run_names_its_seed(capsys, monkeypatch, failed, says):
    real = experiment.simulate

    def flaky(kwargs):
        if kwargs["seed"] == 13:
            return failed
        return real(kwargs)

    monkeypatch.setattr(experiment, "simulate", flaky)
    code, out, err = run_main(capsys, "--preset", "table1-n2", "--runs", "5", "--seed", "10", "--duration", "100",
                              "--workers", "1")
    assert code == 1 and out == ""
    assert err.splitlines()[-1] == f"hail: error: run 4 (seed 13) failed: {says}"


# -- plot, progress, workers -------------------------------------------------------------


def test_plot_writes_a_png_of_the_first_runs_speeds(capsys, tmp_path, monkeypatch):
    from hail_algorithms.experiments.stigmergy import plot

    seen = {}
    real = plot.plot_speeds

    def spy(path, series, end_time, units, title, predicted_speed=None):
        seen.update(series=series, end=end_time, units=units)
        return real(path, series, end_time, units, title, predicted_speed)

    monkeypatch.setattr(plot, "plot_speeds", spy)
    target = tmp_path / "speeds.png"
    rep, _ = run_json(capsys, "--preset", "table1-n2", "--runs", "1", "--duration", "300", "--seed", "7",
                      "--workers", "1", "--plot", str(target))
    assert target.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert rep["plot"] == {"file": str(target), "seed": 7}
    assert sorted(seen["series"]) == ["ferry1", "ferry2"] and seen["units"]["speed"] == "units/step"
    # What is drawn is the first run's requested speeds: an independent run of seed 7 recorded the same,
    # and each speed after a contact is eq. (1) of the pheromone read there.
    settings, _, _ = resolve("--preset", "table1-n2", "--duration", "300", "--seed", "7")
    again = experiment.simulate(experiment.run_kwargs(settings, 7))
    for vid, points in seen["series"].items():
        assert len(points) > 5 and points == again.recorder.series("requested_speed_m_s", vid)
        readings = again.recorder.series("pheromone", vid)
        assert [v for _, v in points[1:]] == pytest.approx([0.1 + 0.4 * (1 - p) for _, p in readings][:len(points) - 1])
        assert [t for t, _ in points] == sorted(t for t, _ in points)
    assert seen["end"] == pytest.approx(300.0)


def test_plot_without_matplotlib_is_a_one_line_error(capsys, tmp_path, monkeypatch):
    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    code, out, err = run_main(capsys, "--preset", "table1-n2", "--runs", "1", "--workers", "1",
                              "--plot", str(tmp_path / "x.png"))
    assert code == 2 and out == "" and not (tmp_path / "x.png").exists()
    assert err.startswith("hail: error: --plot needs matplotlib") and err.count("\n") == 1


def test_progress_counts_runs_and_stays_quiet_for_one():
    out = io.StringIO()
    p = experiment.Progress(20, out)
    for _ in range(20):
        p.step()
    lines = out.getvalue().splitlines()
    assert lines[-1].endswith("20/20 runs") and len(lines) == 10 and lines[0].endswith("2/20 runs")
    quiet = io.StringIO()
    one = experiment.Progress(1, quiet)
    one.step()
    assert quiet.getvalue() == ""


def test_a_single_run_draws_no_progress(capsys):
    code, _, err = run_main(capsys, "--preset", "table1-n2", "--runs", "1", "--duration", "100", "--workers", "1")
    assert code == 0 and "runs" not in err


def test_two_workers_give_the_same_numbers_as_one(capsys):
    args = ("--preset", "table1-n2", "--runs", "4", "--duration", "400", "--seed", "21")
    one, _ = run_json(capsys, *args, "--workers", "1")
    two, err = run_json(capsys, *args, "--workers", "2")
    assert one["workers"] == 1 and two["workers"] == 2
    assert two["metrics"] == one["metrics"]
    assert two["parameters"] == one["parameters"]
    assert "4/4 runs" in err
    other, _ = run_json(capsys, "--preset", "table1-n2", "--runs", "4", "--duration", "400", "--seed", "22",
                        "--workers", "2")
    assert other["metrics"]["dissemination_time"] != one["metrics"]["dissemination_time"]  # seeds matter


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] not in "ZX"
    except OSError:
        return False


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads the worker processes from /proc")
@pytest.mark.parametrize("sig, code", [("SIGTERM", 143), ("SIGINT", 130)])
def test_a_signal_to_the_sweep_alone_stops_its_busy_workers(sig, code):
    import signal

    def ctrl_c_as_at_a_terminal():  # a background test run may inherit SIGINT ignored
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    proc = subprocess.Popen([str(HAIL), "experiment", "stigmergy", "--preset", "table1-n2", "--runs", "100",
                             "--workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            preexec_fn=ctrl_c_as_at_a_terminal)
    try:
        assert "runs" in proc.stderr.readline()  # the first progress line: the workers are busy
        workers = _children(proc.pid)
        assert workers
        os.kill(proc.pid, getattr(signal, sig))  # the parent only, not its process group
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == code, err
    assert err.strip().splitlines()[-1] in ("hail: error: terminated", "hail: error: interrupted")
    assert "Traceback" not in err
    assert not [w for w in workers if _alive(w)]
