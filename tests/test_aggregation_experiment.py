"""``hail experiment aggregation``: options, the JSON schema, the table beside Table IV, the plot."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hail import registry
from hail_algorithms.experiments.aggregation import experiment
from hail_algorithms.experiments.aggregation.presets import COLUMNS, PRESET_NAMES, preset

ROOT = Path(__file__).resolve().parents[1]
HAIL = Path(sys.executable).with_name("hail")


def run_main(capsys, *argv):
    code = experiment.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def run_json(capsys, *argv):
    code, out, err = run_main(capsys, *argv, "--json", "--workers", "1")
    assert code == 0, err
    return json.loads(out)


@pytest.fixture(autouse=True)
def _no_ambient_secret(monkeypatch):
    monkeypatch.delenv("HAIL_AGGREGATION_SECRET", raising=False)


def test_the_experiment_is_registered():
    assert registry.load(registry.EXPERIMENTS, "aggregation") is experiment.main
    assert "aggregation" in registry.names(registry.ALGORITHMS)


def test_the_json_report_keys_the_metrics_by_the_papers_names(capsys):
    rep = run_json(capsys, "--preset", "1.25x0.75", "--runs", "3")
    assert rep["schema"] == "hail.aggregation.experiment/1" and rep["experiment"] == "aggregation"
    assert rep["parameters"]["runs"] == 3 and rep["parameters"]["altitude_m"] == 1.5
    assert rep["parameters"]["paper"]["kappa_per_m2"] == 0.001
    assert rep["fitted"]["parameters"] == ["attraction_gain", "return_tolerance_m"]
    assert set(rep["thresholds"]) == {"exchange_range_m", "return_tolerance_m", "safety_distance_m"}
    [row] = rep["rows"]
    assert row["size_m"] == [1.25, 0.75] and row["runs"] == 3
    assert list(row["metrics"]) == list(COLUMNS)
    for name in COLUMNS:
        m = row["metrics"][name]
        assert m["mean"] > 0 and m["sd"] is not None and m["n"] == 3
        assert m["paper"]["simulation"] == preset("1.25x0.75").simulation[name]
    assert row["metrics"]["TotTD"]["paper"]["simulation"]["mean"] == 12.28
    assert row["safety"]["min_separation_m"] >= row["safety"]["safety_distance_m"]
    assert row["safety"]["outside_fence_samples"] == 0
    assert row["messages"]["coordination"] == 0 and row["messages"]["data"] == 15
    assert row["dissemination"]["runs_reaching_all"] == 3
    assert row["dissemination"]["long_side_paths"] == ["long-short-long"]
    assert rep["growth"] == [] and "public" in rep["secret"]["source"]


def test_all_four_presets_print_the_table_with_the_growth_per_step(capsys):
    code, out, err = run_main(capsys, "--runs", "1", "--workers", "1")
    assert code == 0, err
    for name in PRESET_NAMES:
        w, l = name.split("x")
        assert f"{w} x {l} m" in out
    assert "12.28 ± 0.00" in out and "29.02 ± 0.28" in out  # the paper's simulation and flight TotTD
    assert out.count("RenTL") >= 4 and "TotTD growth per size step" in out
    assert "paper: sim +1.87 s" in out and "0 coordination" in out


def test_the_growth_is_reported_beside_the_papers(capsys):
    rep = run_json(capsys, "--preset", "all", "--runs", "1")
    assert len(rep["rows"]) == 4 and len(rep["growth"]) == 3
    first = rep["growth"][0]
    assert first["paper"]["simulation_s"] == pytest.approx(14.15 - 12.28)
    assert first["paper"]["experiment_s"] == pytest.approx(17.31 - 11.33)
    totals = [r["metrics"]["TotTD"]["mean"] for r in rep["rows"]]
    assert first["TotTD_s"] == pytest.approx(totals[1] - totals[0])
    assert totals == sorted(totals)


def test_a_size_and_the_altitude_are_taken(capsys):
    rep = run_json(capsys, "--size", "2x1", "--runs", "1", "--altitude", "2.0")
    assert rep["rows"][0]["size_m"] == [2.0, 1.0] and rep["rows"][0]["preset"] is None
    assert rep["rows"][0]["metrics"]["RenTL"]["paper"] is None
    assert rep["parameters"]["altitude_m"] == 2.0


def test_the_secret_decides_the_runs(capsys, tmp_path, monkeypatch):
    a = run_json(capsys, "--preset", "1.25x0.75", "--runs", "2")
    again = run_json(capsys, "--preset", "1.25x0.75", "--runs", "2")
    assert a["rows"] == again["rows"]  # reproducible
    f = tmp_path / "secret"
    f.write_text("a base secret in a file, 32 byte\n")
    b = run_json(capsys, "--preset", "1.25x0.75", "--runs", "2", "--secret-file", str(f))
    assert "file" in b["secret"]["source"]
    assert b["rows"][0]["metrics"]["RetTL"] != a["rows"][0]["metrics"]["RetTL"]
    monkeypatch.setenv("HAIL_AGGREGATION_SECRET", "a base secret in the environment")
    c = run_json(capsys, "--preset", "1.25x0.75", "--runs", "2")
    assert "HAIL_AGGREGATION_SECRET" in c["secret"]["source"]


@pytest.mark.parametrize("argv, fragment", [
    (["--size", "2"], "not a size WxL"),
    (["--size=-1x2"], "each side"), (["--size", "0x2"], "each side"),
    (["--size", "0.5x0.3"], "exchange_range_m"),  # a pair would count as met at its vertices
    (["--preset", "1x1"], "invalid choice"),
    (["--size", "2x1", "--preset", "1.25x0.75"], "not allowed with"),
    (["--runs", "0"], "--runs"),
    (["--secret-file", "/nonexistent/secret"], "cannot read"),
])
def test_bad_options_exit_2_with_one_line(capsys, argv, fragment):
    code, out, err = run_main(capsys, *argv)
    assert code == 2 and out == ""
    assert err.startswith("hail: error:") and err.count("\n") == 1 and fragment in err


def test_the_plot_shows_the_tracks(capsys, tmp_path):
    png = tmp_path / "tracks.png"
    code, out, err = run_main(capsys, "--preset", "2.50x1.50", "--runs", "1", "--workers", "1", "--plot", str(png))
    assert code == 0, err
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert f"plot: {png}" in out


def test_workers_give_the_same_numbers(capsys):
    one = run_json(capsys, "--preset", "1.25x0.75", "--runs", "4")
    code, out, err = run_main(capsys, "--preset", "1.25x0.75", "--runs", "4", "--json", "--workers", "2")
    assert code == 0, err
    assert json.loads(out)["rows"] == one["rows"]


def test_the_command_line_entry():
    proc = subprocess.run([str(HAIL), "experiment", "aggregation", "--preset", "1.25x0.75", "--runs", "1",
                           "--workers", "1"], capture_output=True, text=True, cwd=ROOT, timeout=120,
                          env={"PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    assert "1.25 x 0.75 m" in proc.stdout and "1.38 ± 0.00" in proc.stdout
