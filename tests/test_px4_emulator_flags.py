"""``hail emulate px4``'s flags: any value, numeric or not, ends in a configuration or a one-line
usage error (exit 2), never a traceback. In-process over the flag parser; bounded and seeded."""

from __future__ import annotations

import contextlib
import io
import math

import pytest
from hypothesis import given, settings, strategies as st

pytest.importorskip("pymavlink")

from hail_drivers.mavsdk.emulator.cli import UsageError, build_parser, configs, main  # noqa: E402

FLOAT_FLAGS = ("--spacing", "--rate-hz", "--fix-delay", "--max-accel", "--battery-drain", "--loss", "--latency-ms",
               "--drop-link-after", "--duration")
INT_FLAGS = ("--count", "--base-port", "--listen-base-port", "--seed")
PARAMS = ("MPC_XY_VEL_MAX", "MPC_ACC_HOR", "COM_DISARM_LAND", "COM_HOME_EN", "MIS_TAKEOFF_ALT")

numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**6, 10**6),
                    st.sampled_from(["nan", "inf", "-inf", "-5", "0", "1e308", "-0", "x"]))
text_number = numbers.map(str)
flag = st.one_of(
    st.tuples(st.sampled_from(FLOAT_FLAGS + INT_FLAGS), text_number),
    st.tuples(st.just("--param"), st.builds(lambda n, v: f"{n}={v}", st.sampled_from(PARAMS), text_number)),
    st.tuples(st.just("--stream"), text_number.map(lambda v: f"ATTITUDE={v}")),
    st.tuples(st.just("--origin"), st.lists(text_number, min_size=3, max_size=3).map(",".join)),
    st.tuples(st.just("--start"), st.lists(text_number, min_size=2, max_size=3).map(",".join)),
    st.tuples(st.just("--profile"), st.sampled_from(["ideal", "realistic", "Realistic", "", "x"])),
    st.tuples(st.just("--gust"), st.builds(lambda at, v, d: f"{at}:{v}:{d}", text_number,
                                           st.lists(text_number, min_size=1, max_size=4).map(",".join), text_number)),
    st.tuples(st.just("--gust"), st.lists(text_number, min_size=1, max_size=4).map(":".join)),
    # the truth log is only checked here (a directory to write in), never opened
    st.tuples(st.just("--truth-log"), st.sampled_from(["", "/", ".", "truth.csv", "/nonexistent-dir/t.csv"])),
)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.lists(flag, max_size=4))
def test_no_flag_value_gives_a_traceback(flags):
    argv = [f"{name}={value}" for name, value in flags]
    try:
        args = build_parser().parse_args(argv)
    except SystemExit:
        return  # argparse's own usage error
    try:
        nodes = configs(args)
    except UsageError:
        return
    for node in nodes:  # what was accepted is sane
        assert 0 < node.position_hz <= 1000
        assert all(v == v and abs(v) != float("inf") for v in node.params.values())
        assert node.profile.name in ("ideal", "realistic")
        for g in node.gusts:
            assert g.at_s >= 0 and 0 < g.duration_s < math.inf and all(math.isfinite(c) for c in g.velocity)


@pytest.mark.parametrize("argv", [["--rate-hz", "inf"], ["--latency-ms", "nan"], ["--duration", "nan"],
                                  ["--param", "MPC_XY_VEL_MAX=-5"], ["--drop-link-after", "nan"],
                                  ["--fix-delay", "inf"], ["--spacing", "nan"], ["--start", "nan,0"],
                                  ["--battery-drain", "-1"], ["--loss", "nan"], ["--max-accel", "inf"],
                                  ["--stream", "ATTITUDE=inf"], ["--origin", "0,0,nan"], ["--seed", "-1"],
                                  ["--gust", "1:nan,0:1"], ["--gust", "1:1,0:0"], ["--gust", "1:1,0"],
                                  ["--gust", "1:1,0,0,0:1"], ["--gust=-1:1,0:1"],
                                  ["--truth-log", "/nonexistent-dir/t.csv"], ["--truth-log", "/"],
                                  ["--profile", "realistic", "--rate-hz", "0"]])
def test_each_bad_number_is_a_usage_error_with_exit_2(argv):
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert main(argv) == 2
    assert err.getvalue().startswith("hail: error: ") and err.getvalue().count("\n") == 1


def campaign(examples: int, seed: int) -> dict:
    """``examples`` random flag lines through the emulator's parser, without pytest: counted."""
    from hypothesis import HealthCheck, Phase
    from hypothesis import seed as seeded

    counts = {"cases": 0, "tracebacks": 0, "accepted_bad": 0}

    @seeded(seed)
    @settings(max_examples=examples, deadline=None, database=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(st.lists(flag, max_size=4))
    def check(flags):
        counts["cases"] += 1
        try:
            with contextlib.redirect_stderr(io.StringIO()):  # argparse's usage lines
                test_no_flag_value_gives_a_traceback.hypothesis.inner_test(flags)
        except AssertionError:
            counts["accepted_bad"] += 1
        except Exception:  # noqa: BLE001 - counted, the campaign goes on
            counts["tracebacks"] += 1

    check()
    return counts
