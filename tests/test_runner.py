"""The runner: the example's 900 s patrol on the simulator and on the mock, the run log, failures, and the
final hold (or landing)."""

from __future__ import annotations

import csv
import json
import math
from collections import defaultdict
from pathlib import Path

import pytest

import hail
from hail import Algorithm, CommandRejected, HailError, clock, registry
from hail.runlog import _COLUMNS

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "patrol.yaml"
KINDS = ("states", "commands", "events", "variables")


# -- the expected patrol, from the geometry alone -----------------------------------------


def expected_patrol(cfg: hail.Config, climb_rate_m_s: float) -> dict:
    """Arrival times and final position per vehicle.

    Launch: vehicle k takes off at k * stagger_s and climbs from its start at ``climb_rate_m_s`` to its layer
    (altitude + separation * (n - 1 - k): the first launched flies highest); Autonomy Mode goes on for all
    when the last one is up. Patrol: vehicle k starts with waypoint k * W // n and flies the legs at the
    commanded speed, holding its layer.
    """
    launch, n = cfg.run.launch, len(cfg.vehicles)
    waypoints = cfg.algorithm.params["waypoints"]
    speed = cfg.algorithm.params["speed_m_s"]
    duration = cfg.run.duration_s
    alts = [launch.altitude_m + launch.separation_m * (n - 1 - k) for k in range(n)]
    up_at = [k * launch.stagger_s + (alts[k] - cfg.vehicles[k].start[2]) / climb_rate_m_s for k in range(n)]
    t_auto = max(up_at)
    out = {}
    for k, v in enumerate(cfg.vehicles):
        x, y = v.start[0], v.start[1]
        i = k * len(waypoints) // n
        t = t_auto
        arrivals = []
        while True:
            tx, ty = waypoints[i % len(waypoints)]
            leg_s = math.hypot(tx - x, ty - y) / speed
            if t + leg_s > duration:
                f = (duration - t) / leg_s
                final = (x + (tx - x) * f, y + (ty - y) * f, alts[k])
                break
            t += leg_s
            arrivals.append((t, i % len(waypoints)))
            x, y = tx, ty
            i += 1
        out[v.id] = {"altitude_m": alts[k], "takeoff_s": k * launch.stagger_s, "up_s": up_at[k],
                     "autonomy_s": t_auto, "arrivals": arrivals, "final": final}
    return out


def read_jsonl(path: Path) -> list[dict]:
    lines = path.read_text().splitlines()
    return [json.loads(line) for line in lines]  # every line must parse


def read_csv(path: Path) -> tuple[list[str], list[dict]]:
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        return list(reader.fieldnames or []), list(reader)


def last_command_per_vehicle(commands: list[dict]) -> dict[str, dict]:
    last = {}
    for c in commands:
        last[c["vehicle"]] = c
    return last


# -- shared runs ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def example_cfg() -> hail.Config:
    return hail.load_config(EXAMPLE)


@pytest.fixture(scope="module")
def sim_run(example_cfg, tmp_path_factory):
    folder = tmp_path_factory.mktemp("sim-jsonl")
    result = hail.run(example_cfg, log_dir=folder)
    print(f"900 s sim patrol: {result.wall_time_s:.3f} s wall")
    return result, folder


@pytest.fixture(scope="module")
def sim_run_csv(tmp_path_factory):
    folder = tmp_path_factory.mktemp("sim-csv")
    cfg = hail.load_config(EXAMPLE, {"run.log.format": "csv"})
    return hail.run(cfg, log_dir=folder), folder


@pytest.fixture(scope="module")
def mock_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("mock")
    cfg = hail.load_config(EXAMPLE, {"defaults.driver": "mock"})
    result = hail.run(cfg, log_dir=folder)
    print(f"900 s mock patrol: {result.wall_time_s:.3f} s wall")
    return cfg, result, folder


@pytest.fixture
def clean_registry():
    local = {g: dict(v) for g, v in registry._local.items()}
    yield
    for g, v in local.items():
        registry._local[g].clear()
        registry._local[g].update(v)
        for key in [k for k in registry._loaded if k[0] == g and k[1] not in v]:
            del registry._loaded[key]


def small_cfg(algorithm: str, params: dict | None = None, **run) -> hail.Config:
    data = {
        "world": {"geofence": {"polygon": [[-10, -10], [50, -10], [50, 40], [-10, 40]], "altitude_max_m": 30}},
        "vehicles": [{"id": "a", "start": [0, 0, 0]}, {"id": "b", "start": [3, 0, 0]}],
        "algorithm": {"name": algorithm, "params": params or {}},
        "run": {"duration_s": 300, **run},
    }
    return hail.parse_config(data)


# -- the 900 s patrol on the simulator ---------------------------------------------------


def test_sim_defaults_assumed_by_the_geometry():
    from hail_drivers.sim import SimDriver

    assert SimDriver.Options().climb_rate_m_s == 1.0


def test_patrol_runs_900_s_of_virtual_time(sim_run):
    result, folder = sim_run
    assert result.stopped_by == "duration" and result.error is None
    assert result.clock == "virtual"
    assert result.run_time_s == pytest.approx(900.0, abs=1e-9)
    assert result.log_dir == str(folder)
    print(f"wall time {result.wall_time_s:.3f} s for {result.run_time_s:.0f} s virtual")


def test_patrol_arrivals_match_the_geometry(sim_run, example_cfg):
    result, _ = sim_run
    expected = expected_patrol(example_cfg, climb_rate_m_s=1.0)
    counts = {vid: len(e["arrivals"]) for vid, e in expected.items()}
    assert counts == {"ferry1": 51, "ferry2": 50, "ferry3": 50}  # the hand computation agrees with the model
    assert result.algorithm["arrivals"] == counts
    assert result.algorithm["total_arrivals"] == sum(counts.values())
    assert "rejections" not in result.algorithm
    for vid, e in expected.items():
        assert result.vehicles[vid]["position"] == pytest.approx(e["final"], abs=1e-3)
        assert result.vehicles[vid]["in_air"] is True
        assert result.vehicles[vid]["rejected"] == 0


def test_patrol_log_matches_the_geometry(sim_run, example_cfg):
    _, folder = sim_run
    expected = expected_patrol(example_cfg, climb_rate_m_s=1.0)
    commands = read_jsonl(folder / "commands.jsonl")
    takeoffs = [c for c in commands if c["command"] == "takeoff"]
    assert [(c["vehicle"], c["altitude_m"], c["t"]) for c in takeoffs] == [
        (vid, e["altitude_m"], pytest.approx(e["takeoff_s"])) for vid, e in expected.items()]
    assert [c["altitude_m"] for c in takeoffs] == [14.0, 12.0, 10.0]  # first launched highest
    events = read_jsonl(folder / "events.jsonl")
    on = [e for e in events if e["event"] == "autonomy_on"]
    assert sorted(e["vehicle"] for e in on) == ["ferry1", "ferry2", "ferry3"]
    assert all(e["t"] == pytest.approx(14.0) for e in on)
    waypoints = defaultdict(list)
    for r in read_jsonl(folder / "variables.jsonl"):
        if r["name"] == "waypoint":
            waypoints[r["vehicle"]].append((r["t"], r["value"]))
    for vid, e in expected.items():
        got = waypoints[vid]
        assert [w for _, w in got] == [w for _, w in e["arrivals"]]
        assert [t for t, _ in got] == pytest.approx([t for t, _ in e["arrivals"]], abs=1e-6)


def test_run_log_files_jsonl(sim_run):
    _, folder = sim_run
    for kind in KINDS:
        assert (folder / f"{kind}.jsonl").is_file(), kind
    states = read_jsonl(folder / "states.jsonl")
    assert states and all(list(s) == _COLUMNS["states"] for s in states)
    last_t = defaultdict(lambda: -1.0)
    for s in states:
        assert s["t"] >= last_t[s["vehicle"]]
        last_t[s["vehicle"]] = s["t"]
        assert -1.0 <= s["z"] <= 30.0 and -10 <= s["x"] <= 50 and -10 <= s["y"] <= 40  # inside the fence
    commands = read_jsonl(folder / "commands.jsonl")
    assert all({"t", "vehicle", "path", "command", "accepted", "reason", "detail"} <= set(c) for c in commands)
    gotos = [c for c in commands if c["command"] == "goto" and c["path"] == "algorithm"]
    assert len(gotos) == 151 + 3  # one per arrival, plus the leg each vehicle was flying at the end
    assert all(c["accepted"] and c["speed_m_s"] == 2.0 and len(c["target"]) == 3 for c in gotos)
    variables = read_jsonl(folder / "variables.jsonl")
    assert {v["name"] for v in variables} == {"requested_speed_m_s", "waypoint"}


def test_run_log_files_csv(sim_run, sim_run_csv):
    result_csv, folder_csv = sim_run_csv
    _, folder_jsonl = sim_run
    assert result_csv.stopped_by == "duration"
    for kind in KINDS:
        header, rows = read_csv(folder_csv / f"{kind}.csv")
        assert header == _COLUMNS[kind]
        assert len(rows) == len(read_jsonl(folder_jsonl / f"{kind}.jsonl")), kind  # same seed, same run
    _, commands = read_csv(folder_csv / "commands.csv")
    goto = next(c for c in commands if c["command"] == "goto")
    assert json.loads(goto["args"])["speed_m_s"] == 2.0
    _, states = read_csv(folder_csv / "states.csv")
    assert all(math.isfinite(float(s["x"])) and s["in_air"] in ("True", "False") for s in states)
    assert result_csv.algorithm == sim_run[0].algorithm


def test_every_vehicle_ends_holding(sim_run, mock_run):
    for folder in (sim_run[1], mock_run[2]):
        last = last_command_per_vehicle(read_jsonl(folder / "commands.jsonl"))
        assert set(last) == {"ferry1", "ferry2", "ferry3"}
        for c in last.values():
            assert c["command"] == "hold" and c["accepted"] and c["t"] == pytest.approx(900.0)


def test_result_has_the_recorder(sim_run):
    result, _ = sim_run
    assert len(result.recorder.series("waypoint", "ferry1")) == 51
    assert set(result.recorder.names) == {"requested_speed_m_s", "waypoint"}


# -- the same configuration on the mock driver -------------------------------------------


def test_same_config_on_the_mock_driver(mock_run):
    cfg, result, folder = mock_run
    assert {cfg.driver_of(v) for v in cfg.vehicles} == {"mock"}
    assert result.stopped_by == "duration" and result.clock == "virtual"
    assert result.run_time_s == pytest.approx(900.0, abs=1e-9)
    from hail.testing.mock import MockOptions

    expected = expected_patrol(cfg, climb_rate_m_s=MockOptions().climb_rate_m_s)
    for vid, e in expected.items():
        assert result.algorithm["arrivals"][vid] > 0
        assert abs(result.algorithm["arrivals"][vid] - len(e["arrivals"])) <= 1
    logged = {kind: read_jsonl(folder / f"{kind}.jsonl") for kind in KINDS}
    for vid, e in expected.items():  # one accepted algorithm goto per leg begun, each in the log
        gotos = [c for c in logged["commands"] if c["vehicle"] == vid and c["path"] == "algorithm"
                 and c["command"] == "goto" and c["accepted"]]
        assert len(gotos) == result.algorithm["arrivals"][vid] + 1
        on = [ev for ev in logged["events"] if ev["vehicle"] == vid and ev["event"] == "autonomy_on"]
        assert len(on) == 1
    assert {s["vehicle"] for s in logged["states"]} == set(expected)
    waypoints = [r for r in logged["variables"] if r["name"] == "waypoint"]
    assert len(waypoints) == result.algorithm["total_arrivals"]
    print(f"mock: {result.algorithm['total_arrivals']} arrivals in {result.wall_time_s:.3f} s wall")


def test_run_accepts_a_path():
    result = hail.run(str(EXAMPLE))
    assert result.stopped_by == "duration" and result.log_dir is None
    assert result.algorithm["total_arrivals"] == 151


# -- failures, early ends, landing ----------------------------------------------------------


class Boom(Algorithm):
    async def run(self, ctx):
        await ctx.agents[0].wait_autonomous()
        await clock.sleep(5)
        raise RuntimeError("boom after five seconds")


class HailBoom(Algorithm):
    async def run(self, ctx):
        await clock.sleep(5)
        raise HailError("the algorithm gave up")


class QuickExit(Algorithm):
    async def run(self, ctx):
        agent = ctx.agents[0]
        await agent.wait_autonomous()
        cmd = await agent.goto((10, 0, agent.state.position.z), speed_m_s=2.0)
        await cmd.arrived(0.1, 60)
        ctx.recorder.record("done", True, agent.id)
        return {"ok": True}


@pytest.mark.parametrize("cls, message", [(Boom, "RuntimeError: boom after five seconds"),
                                          (HailBoom, "the algorithm gave up")])
def test_an_algorithm_that_raises_stops_the_run_with_its_message(clean_registry, tmp_path, cls, message):
    registry.register(registry.ALGORITHMS, "test-raises", cls)
    result = hail.run(small_cfg("test-raises"), log_dir=tmp_path)
    assert result.stopped_by == "error"
    assert message in result.error
    assert result.run_time_s == pytest.approx(12.0 + 5.0)  # launch: 2 s stagger + 10 m at 1 m/s; then 5 s
    last = last_command_per_vehicle(read_jsonl(tmp_path / "commands.jsonl"))
    assert {c["command"] for c in last.values()} == {"hold"}
    for kind in KINDS:
        assert (tmp_path / f"{kind}.jsonl").is_file()


def test_a_rejected_goto_that_the_algorithm_does_not_handle_is_an_error(tmp_path):
    cfg = small_cfg("patrol", {"waypoints": [[0, 0], [80, 0]], "speed_m_s": 2.0})  # (80, 0) is outside the fence
    result = hail.run(cfg, log_dir=tmp_path)
    assert result.stopped_by == "error"
    assert "OUT_OF_BOUNDS" in result.error
    # Vehicle b's first waypoint is (80, 0); a reaches (0, 0) at once and asks for (80, 0) too.
    assert result.algorithm["rejections"] == {"OUT_OF_BOUNDS": 2}
    commands = read_jsonl(tmp_path / "commands.jsonl")
    rejected = [c for c in commands if not c["accepted"]]
    assert sorted(c["vehicle"] for c in rejected) == ["a", "b"]
    assert {c["reason"] for c in rejected} == {"OUT_OF_BOUNDS"}
    assert all("outside the geofence" in c["detail"] for c in rejected)
    assert not any(c["command"] == "goto" and c["accepted"] and c["target"][0] == 80 for c in commands)


def test_an_algorithm_that_returns_ends_the_run(clean_registry):
    registry.register(registry.ALGORITHMS, "test-quick", QuickExit)
    result = hail.run(small_cfg("test-quick"))
    assert result.stopped_by == "algorithm" and result.error is None
    assert result.run_time_s == pytest.approx(12.0 + 5.0)  # (0,0) -> (10,0) at 2 m/s
    assert result.recorder.series("done") == [(pytest.approx(17.0), True)]


def test_on_stop_land_ends_with_every_vehicle_landed(tmp_path):
    cfg = hail.load_config(EXAMPLE, {"run.on_stop": "land", "run.duration_s": 100})
    result = hail.run(cfg, log_dir=tmp_path)
    assert result.stopped_by == "duration" and result.run_time_s == pytest.approx(100.0)
    last = last_command_per_vehicle(read_jsonl(tmp_path / "commands.jsonl"))
    assert {(c["command"], c["accepted"]) for c in last.values()} == {("land", True)}
    for vid, s in result.vehicles.items():
        assert s["in_air"] is False and s["position"][2] == pytest.approx(0.0, abs=1e-9), vid
    final_state = {}
    for s in read_jsonl(tmp_path / "states.jsonl"):
        final_state[s["vehicle"]] = s
    assert all(not s["in_air"] and not s["armed"] for s in final_state.values())


def test_on_stop_land_on_the_mock_driver(tmp_path):
    cfg = hail.load_config(EXAMPLE, {"run.on_stop": "land", "run.duration_s": 60, "defaults.driver": "mock"})
    result = hail.run(cfg, log_dir=tmp_path)
    assert all(s["in_air"] is False for s in result.vehicles.values())
    last = last_command_per_vehicle(read_jsonl(tmp_path / "commands.jsonl"))
    assert {c["command"] for c in last.values()} == {"land"}


def test_launch_that_cannot_finish_is_an_error(tmp_path):
    # The fence's ceiling is below the first vehicle's launch layer: its takeoff is refused.
    # (Validation refuses such a fence; the runner must still cope with a launch that fails.)
    with pytest.raises(hail.ConfigError, match="run.launch.altitude_m"):
        hail.load_config(EXAMPLE, {"world.geofence.altitude_max_m": 13.0})
    cfg = hail.load_config(EXAMPLE)
    world = cfg.world.model_copy(update={"geofence": cfg.world.geofence.model_copy(update={"altitude_max_m": 13.0})})
    cfg = cfg.model_copy(update={"world": world})
    result = hail.run(cfg, log_dir=tmp_path)
    assert result.stopped_by == "error" and "OUT_OF_BOUNDS" in result.error
    assert result.algorithm["total_arrivals"] == 0  # the algorithm never started
    commands = read_jsonl(tmp_path / "commands.jsonl")
    assert [c for c in commands if c["command"] == "takeoff" and not c["accepted"]][0]["vehicle"] == "ferry1"


def test_reporter_is_told(clean_registry):
    class Recording:
        def __init__(self):
            self.calls = []

        def started(self, run, virtual):
            self.calls.append(("started", virtual, run.config.run.duration_s, len(run.swarm)))

        def tick(self, now_s, force=False):
            self.calls.append(("tick", now_s, force))

        def finished(self):
            self.calls.append(("finished",))

    rep = Recording()
    hail.run(small_cfg("patrol", {"waypoints": [[0, 0], [10, 0]], "speed_m_s": 2.0}), reporter=rep)
    assert rep.calls[0] == ("started", True, 300, 2)
    assert rep.calls[-1] == ("finished",)
    ticks = [c[1] for c in rep.calls if c[0] == "tick"]
    assert len(ticks) > 100 and ticks == sorted(ticks) and ticks[-1] <= 300
    assert rep.calls[-2] == ("tick", 300, True)  # the final state is always shown


def test_virtual_clock_with_a_real_time_driver_is_refused(clean_registry):
    from hail.testing import MockDriver

    class RealMock(MockDriver):
        virtual = False

    registry.register(registry.DRIVERS, "test-realmock", RealMock)
    with pytest.raises(hail.ConfigError) as info:  # refused at validation already
        hail.load_config(EXAMPLE, {"defaults.driver": "test-realmock", "run.clock": "virtual"})
    assert info.value.path == "run.clock"
    cfg = hail.load_config(EXAMPLE, {"defaults.driver": "test-realmock"}, check_plugins=False)
    cfg = cfg.model_copy(update={"run": cfg.run.model_copy(update={"clock": "virtual"})})
    with pytest.raises(hail.ConfigError) as info:  # and by the runner, for a config built without it
        hail.run(cfg)
    assert info.value.path == "run.clock"


def test_command_rejected_is_a_hail_error():
    assert issubclass(CommandRejected, HailError)


# -- the run log on its own -------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["jsonl", "csv"])
def test_run_log_has_a_file_per_kind_even_when_empty(tmp_path, fmt):
    from hail.runlog import RunLog

    log = RunLog(tmp_path / "log", fmt)
    log.close()
    for kind in KINDS:
        text = (tmp_path / "log" / f"{kind}.{fmt}").read_text()
        assert text == ("" if fmt == "jsonl" else ",".join(_COLUMNS[kind]) + "\n"), kind


async def test_run_log_keeps_its_files_after_close(tmp_path):
    from hail.runlog import RunLog

    log = RunLog(tmp_path, "jsonl")
    log.write("variable", {"vehicle": "a", "name": "x", "value": [1, 2]})
    log.write("event", {"vehicle": "a", "event": "e", "detail": ""})
    log.close()
    log.close()  # twice: harmless
    log.write("event", {"vehicle": "a", "event": "late", "detail": ""})  # after close: dropped, not truncating
    assert read_jsonl(tmp_path / "variables.jsonl") == [{"vehicle": "a", "name": "x", "value": [1, 2], "t": 0.0}]
    assert [e["event"] for e in read_jsonl(tmp_path / "events.jsonl")] == ["e"]


def test_run_log_rejects_unknown_formats(tmp_path):
    from hail.runlog import RunLog

    with pytest.raises(ValueError, match="jsonl or csv"):
        RunLog(tmp_path, "parquet")


@pytest.mark.parametrize("where", ["under_a_file", "a_file", "/proc/hail-log", "/sys/hail-log"])
def test_run_log_refuses_a_folder_it_cannot_write(tmp_path, where):
    from hail.runlog import RunLog

    (tmp_path / "f").write_text("x")
    folder = {"under_a_file": tmp_path / "f" / "log", "a_file": tmp_path / "f"}.get(where, where)
    with pytest.raises(hail.ConfigError) as info:
        RunLog(folder, "jsonl")
    assert info.value.path == "run.log.dir" and "cannot write the run log" in str(info.value)


def test_a_run_with_an_unwritable_log_folder_is_refused_before_flying(tmp_path):
    (tmp_path / "f").write_text("x")
    cfg = hail.load_config(EXAMPLE, {"run.duration_s": 5})
    with pytest.raises(hail.ConfigError, match="run.log.dir"):
        hail.run(cfg, log_dir=tmp_path / "f" / "log")


@pytest.mark.parametrize("fmt", ["jsonl", "csv"])
async def test_a_full_disk_stops_that_file_only_and_is_reported(tmp_path, fmt):
    from hail.runlog import RunLog

    log = RunLog(tmp_path, fmt)
    log._files["variables"].close()
    log._files["variables"] = open("/dev/full", "w")  # every flush fails: ENOSPC
    if fmt == "csv":
        import csv as _csv
        log._writers["variables"] = _csv.DictWriter(log._files["variables"], fieldnames=_COLUMNS["variables"])
    for i in range(20_000):  # past any buffer
        log.write("variable", {"vehicle": "a", "name": "x", "value": i, "t": 0.0})
        log.write("event", {"vehicle": "a", "event": "e", "detail": str(i), "t": 0.0})
    log.close()
    assert log.error is not None and "variables" in log.error and "No space left" in log.error
    events = (tmp_path / f"events.{fmt}").read_text().splitlines()
    assert len(events) == 20_000 + (fmt == "csv")  # the other files are complete
    assert events[-1].endswith("19999") or '"19999"' in events[-1]


async def test_a_full_disk_at_close_still_closes_every_other_file(tmp_path):
    from hail.runlog import RunLog

    log = RunLog(tmp_path, "jsonl")
    log._files["commands"].close()
    log._files["commands"] = open("/dev/full", "w")
    log.write("command", {"vehicle": "a", "command": "goto", "accepted": True, "t": 0.0})
    log.write("event", {"vehicle": "a", "event": "e", "detail": "", "t": 0.0})
    log.close()  # the buffered command fails to flush here: recorded, not raised
    assert "commands" in log.error
    assert [e["event"] for e in read_jsonl(tmp_path / "events.jsonl")] == ["e"]


def test_a_run_survives_its_log_failing(tmp_path, monkeypatch):
    from hail import runlog

    opened = runlog.RunLog._out

    def states_to_a_full_disk(self, name):
        if name == "states" and name not in self._files:
            self._files[name] = open("/dev/full", "w")
        return opened(self, name)

    monkeypatch.setattr(runlog.RunLog, "_out", states_to_a_full_disk)
    result = hail.run(hail.load_config(EXAMPLE, {"run.duration_s": 120}), log_dir=tmp_path)
    assert result.stopped_by == "duration" and result.run_time_s == pytest.approx(120)
    assert all(v["accepted"] > 0 for v in result.vehicles.values())
    assert read_jsonl(tmp_path / "commands.jsonl")  # the other kinds were written in full
    assert result.error.startswith("run log: writing ") and "states.jsonl" in result.error  # and it is said


def test_each_run_gets_its_own_folder(tmp_path):
    from hail.runlog import new_run_folder

    folders = [new_run_folder(tmp_path / "runs" / "patrol-20260101-000000") for _ in range(3)]
    assert [f.name for f in folders] == ["patrol-20260101-000000", "patrol-20260101-000000-2",
                                         "patrol-20260101-000000-3"]
    assert all(f.is_dir() for f in folders)
