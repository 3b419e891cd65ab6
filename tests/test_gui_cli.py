"""The command line of the GUI: ``hail run --gui`` and its options, ``hail gui`` as its synonym,
``hail replay``; bad values are one-line errors before anything runs."""

from __future__ import annotations

import pytest

from gui_harness import ROOT
from hail.cli import build_parser, main

STIGMERGY = str(ROOT / "examples" / "stigmergy.yaml")


def test_run_takes_the_gui_options_and_gui_is_its_synonym():
    a = build_parser().parse_args(["run", STIGMERGY, "--gui", "--gui-port", "9001", "--rate", "10"])
    assert (a.gui, a.gui_port, a.rate, a.gui_host, a.foxglove) == (True, 9001, 10.0, "127.0.0.1", False)
    g = build_parser().parse_args(["gui", STIGMERGY, "--duration", "5"])
    assert g.gui is True and g.fn is a.fn and g.duration == 5.0 and g.rate is None
    plain = build_parser().parse_args(["run", STIGMERGY])
    assert plain.gui is False and plain.rate is None  # without --gui nothing changes
    r = build_parser().parse_args(["replay", "runs/x", "--speed", "4", "--paused"])
    assert (r.run_dir, r.speed, r.paused) == ("runs/x", 4.0, True)


@pytest.mark.parametrize("rate", ["0", "-2", "nan"])
def test_a_bad_rate_is_a_one_line_error(rate, capsys, tmp_path):
    assert main(["run", STIGMERGY, "--gui", "--rate", rate, "--log-dir", str(tmp_path / "log")]) == 2
    err = capsys.readouterr().err
    assert "--rate" in err and "Traceback" not in err
    assert not (tmp_path / "log").exists() or not any((tmp_path / "log").iterdir())


def test_replay_of_a_folder_that_is_no_run_log(capsys, tmp_path):
    assert main(["replay", str(tmp_path)]) == 2
    assert "not a run log folder" in capsys.readouterr().err
