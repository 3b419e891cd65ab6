"""Configuration: every kind of mistake names its key path, the bad value and what was expected."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import pydantic
import pytest
import yaml

from hail import Config, ConfigError, HailError, PluginNotFound, load_config, parse_config
from hail.config import errors_of

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "patrol.yaml"
DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture
def base() -> dict:
    return yaml.safe_load(EXAMPLE.read_text())


def error_of(data, **kw) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        parse_config(data, **kw)
    return info.value


def test_the_example_is_valid_and_typed(base):
    cfg = parse_config(base)
    assert isinstance(cfg, Config)
    assert [v.id for v in cfg.vehicles] == ["ferry1", "ferry2", "ferry3"]
    assert cfg.world.origin.lat_deg == pytest.approx(-35.363261)
    assert cfg.world.geofence.polygon[1] == (50.0, -10.0)
    assert cfg.world.limits.max_speed_m_s == 5.0
    assert cfg.run.duration_s == 900 and cfg.run.seed == 1 and cfg.run.clock == "auto"
    assert cfg.run.launch.stagger_s == 2.0 and cfg.run.launch.highest_first is True
    assert cfg.algorithm.params["speed_m_s"] == 2.0
    assert load_config(EXAMPLE) == cfg


def test_config_is_frozen(base):
    cfg = parse_config(base)
    with pytest.raises(pydantic.ValidationError):
        cfg.run.duration_s = 5  # type: ignore[misc]


# -- each kind of mistake -----------------------------------------------------------


def test_missing_key_names_its_path(base):
    del base["run"]["duration_s"]
    err = error_of(base)
    assert err.path == "run.duration_s"
    assert str(err).startswith("run.duration_s: missing key")
    assert err.expected  # says what is required
    assert err.value is None  # not the enclosing mapping


def test_missing_section(base):
    del base["algorithm"]
    err = error_of(base)
    assert err.path == "algorithm" and "missing" in str(err)


def test_wrong_type(base):
    base["run"]["duration_s"] = "long"
    err = error_of(base)
    assert err.path == "run.duration_s" and err.value == "long"
    assert "'long'" in str(err) and "number" in str(err)


def test_wrong_type_of_a_section(base):
    base["world"]["limits"] = [5.0]
    err = error_of(base)
    assert err.path == "world.limits"
    assert "[5.0]" in str(err)


@pytest.mark.parametrize("key, value, path, expectation", [
    (("run", "duration_s"), -5, "run.duration_s", "greater than or equal to 1"),
    (("run", "duration_s"), 0, "run.duration_s", "greater than or equal to 1"),
    (("world", "origin", "lat_deg"), 100, "world.origin.lat_deg", "less than or equal to 90"),
    (("world", "origin", "lon_deg"), -181, "world.origin.lon_deg", "greater than or equal to -180"),
    (("world", "limits", "max_speed_m_s"), 0, "world.limits.max_speed_m_s", "greater than 0"),
    (("run", "launch", "stagger_s"), -1, "run.launch.stagger_s", "greater than or equal to 0"),
    (("run", "clock"), "fast", "run.clock", "'auto', 'virtual' or 'real'"),
    (("run", "on_stop"), "crash", "run.on_stop", "'hold' or 'land'"),
])
def test_out_of_range(base, key, value, path, expectation):
    node = base
    for k in key[:-1]:
        node = node[k]
    node[key[-1]] = value
    err = error_of(base)
    assert err.path == path
    assert err.value == value
    assert str(err).startswith(f"{path}: bad value {value!r}")
    assert expectation in str(err)


def test_unknown_key_typo_under_world_limits(base):
    base["world"]["limits"]["max_sped_m_s"] = 3.0
    err = error_of(base)
    assert err.path == "world.limits.max_sped_m_s"
    assert str(err) == ("world.limits.max_sped_m_s: unknown key "
                        "(expected one of: clip, max_speed_m_s, max_vertical_speed_m_s)")
    assert err.value == 3.0


def test_unknown_top_level_section(base):
    base["vehicle"] = []
    err = error_of(base)
    assert err.path == "vehicle" and "unknown key" in str(err)
    assert "one of: algorithm, defaults, ground_nodes, run, vehicles, world" in str(err)


def test_unknown_key_in_a_list_item(base):
    base["vehicles"][1]["adress"] = "udp://:14541"
    err = error_of(base)
    assert err.path == "vehicles[1].adress"
    assert "one of: address, driver, id, options, start" in str(err)


def test_duplicate_vehicle_ids(base):
    base["vehicles"][2]["id"] = "ferry1"
    err = error_of(base)
    assert err.path == "vehicles[2].id"
    assert "duplicate vehicle id 'ferry1'" in str(err)


def test_no_vehicles(base):
    base["vehicles"] = []
    err = error_of(base)
    assert err.path == "vehicles" and "at least 1" in str(err)


def test_vehicle_start_needs_three_coordinates(base):
    base["vehicles"][1]["start"] = [0, 0]
    err = error_of(base)
    assert err.path.startswith("vehicles[1].start")


@pytest.mark.parametrize("lo, hi", [(40.0, 30.0), (30.0, 30.0), (math.nan, 30.0)])
def test_bad_geofence_band(base, lo, hi):
    base["world"]["geofence"]["altitude_min_m"] = lo
    base["world"]["geofence"]["altitude_max_m"] = hi
    err = error_of(base)
    assert err.path == "world.geofence.altitude_max_m"
    assert f"altitude_max_m ({hi:g}) must be above altitude_min_m ({lo:g})" in str(err)
    assert err.value == hi


def test_geofence_needs_three_vertices(base):
    base["world"]["geofence"]["polygon"] = [[0, 0], [1, 1]]
    err = error_of(base)
    assert err.path == "world.geofence.polygon" and "at least 3" in str(err)


def test_geofence_frame_must_be_local_or_geodetic(base):
    base["world"]["geofence"]["frame"] = "ned"
    err = error_of(base)
    assert err.path == "world.geofence.frame" and "'local' or 'geodetic'" in str(err)


def test_unknown_driver_lists_the_known_ones(base):
    base["vehicles"][1]["driver"] = "simm"
    err = error_of(base)
    assert isinstance(err, PluginNotFound)
    assert err.path == "vehicles[1].driver"
    assert str(err) == "vehicles[1].driver: unknown driver 'simm' (expected one of: crazyflie, mavsdk, mock, sim)"
    assert err.value == "simm"


def test_unknown_default_driver_is_reported_where_it_was_written(base):
    base["defaults"]["driver"] = "px9"
    err = error_of(base)
    assert err.path == "defaults.driver" and "unknown driver 'px9'" in str(err) and "mock, sim" in str(err)
    base["vehicles"][0]["driver"] = "sim"  # a vehicle naming its own driver is not affected by the default
    base["vehicles"][1]["driver"] = "mock"
    base["vehicles"][2]["driver"] = "simm"
    assert error_of(base).path == "vehicles[2].driver"


def test_unknown_algorithm_lists_the_known_ones(base):
    base["algorithm"]["name"] = "patrl"
    err = error_of(base)
    assert isinstance(err, PluginNotFound)
    assert err.path == "algorithm.name"
    assert "unknown algorithm 'patrl'" in str(err) and "one of: aggregation, patrol" in str(err)


def test_plugins_are_not_resolved_when_not_asked(base):
    base["vehicles"][1]["driver"] = "simm"
    base["algorithm"]["name"] = "patrl"
    cfg = parse_config(base, check_plugins=False)
    assert cfg.driver_of(cfg.vehicles[1]) == "simm"


def test_bad_driver_option_value(base):
    base["vehicles"][0]["options"] = {"max_accel_m_s2": -1}
    err = error_of(base)
    assert err.path == "vehicles[0].options.max_accel_m_s2"
    assert str(err).startswith("vehicles[0].options.max_accel_m_s2: bad value -1")
    assert "greater than 0" in str(err)
    assert err.value == -1 and "greater than 0" in err.expected


def test_unknown_driver_option(base):
    base["vehicles"][2]["options"] = {"max_acel_m_s2": 1.0}
    err = error_of(base)
    assert err.path == "vehicles[2].options.max_acel_m_s2" and "unknown key" in str(err)
    assert "max_accel_m_s2" in err.expected and "climb_rate_m_s" in err.expected  # the sim's options


def test_option_of_another_driver_is_unknown_to_this_one(base):
    base["vehicles"][2]["driver"] = "mock"
    base["vehicles"][2]["options"] = {"max_accel_m_s2": 1.0}  # a sim option
    err = error_of(base)
    assert err.path == "vehicles[2].options.max_accel_m_s2" and "unknown key" in str(err)


def test_bad_default_option_is_reported_where_it_was_written(base):
    base["defaults"]["options"] = {"max_accel_m_s2": 0}
    err = error_of(base)
    assert err.path == "defaults.options.max_accel_m_s2"
    assert "bad value 0" in str(err) and "greater than 0" in str(err)


@pytest.mark.parametrize("value, expectation", [(-1, "greater than 0"), ("fast", "valid number"),
                                                (0, "greater than 0")])
def test_bad_algorithm_params(base, value, expectation):
    base["algorithm"]["params"]["speed_m_s"] = value
    err = error_of(base)
    assert err.path == "algorithm.params.speed_m_s"
    assert str(err).startswith(f"algorithm.params.speed_m_s: bad value {value!r}")
    assert expectation in str(err) and err.value == value


def test_missing_and_unknown_algorithm_params(base):
    del base["algorithm"]["params"]["speed_m_s"]
    err = error_of(base)
    assert err.path == "algorithm.params.speed_m_s" and "missing key" in str(err)
    base["algorithm"]["params"].update(speed_m_s=1.0, sped=2.0)
    err = error_of(base)
    assert err.path == "algorithm.params.sped" and "unknown key" in str(err)


def test_several_errors_are_counted(base):
    base["run"]["duration_s"] = -1
    base["world"]["origin"]["lat_deg"] = 100
    err = error_of(base)
    assert str(err).startswith("world.origin.lat_deg: bad value 100") and str(err).endswith("(and 1 more error)")
    assert [e.path for e in errors_of(err)] == ["world.origin.lat_deg", "run.duration_s"]


def test_every_error_is_listed_including_the_plugins(base):
    """Schema errors do not hide driver, option or algorithm errors elsewhere in the file."""
    base["run"]["duration_s"] = -1
    base["world"]["geofence"]["polygon"] = [[0, 0], [0, 0], [0, 0]]
    base["vehicles"][1]["driver"] = "simm"
    base["vehicles"][2]["options"] = {"max_accel_m_s2": -1}
    base["algorithm"]["params"]["speed_m_s"] = "fast"
    err = error_of(base)
    lines = [str(e) for e in errors_of(err)]
    assert len(lines) == 5, lines
    assert lines[0].startswith("world.geofence.polygon: vertices 0 and 1 are the same point (0, 0)")
    assert lines[1].startswith("run.duration_s: bad value -1 (expected ")
    assert lines[2] == "vehicles[1].driver: unknown driver 'simm' (expected one of: crazyflie, mavsdk, mock, sim)"
    assert lines[3].startswith("vehicles[2].options.max_accel_m_s2: bad value -1 (expected ")
    assert lines[4].startswith("algorithm.params.speed_m_s: bad value 'fast' (expected ")
    assert all("\n" not in line for line in lines)
    assert str(err).endswith("(and 4 more errors)")


def test_a_single_error_carries_itself(base):
    base["run"]["duration_s"] = -1
    err = error_of(base)
    assert [str(e) for e in errors_of(err)] == [str(err)]
    assert "more error" not in str(err)


def test_a_bad_default_driver_is_reported_once(base):
    base["defaults"]["driver"] = "px9"
    assert [e.path for e in errors_of(error_of(base))] == ["defaults.driver"]


def test_a_huge_bad_value_is_cut(base):
    base["run"]["duration_s"] = "x" * 100_000
    line = str(error_of(base))
    assert len(line) < 300 and "100002 characters" in line and line.startswith("run.duration_s: bad value 'xxx")


def test_duplicate_ground_node_id_names_its_key(base):
    base["ground_nodes"] = [{"id": "u1", "position": [0, 0, 0]}, {"id": "u1", "position": [5, 0, 0]}]
    err = error_of(base)
    assert str(err).startswith("ground_nodes[1].id: ground node id 'u1' is already used")
    assert len(str(err)) < 200  # not the whole configuration


# -- the geofence and the origin ---------------------------------------------------------

PENTAGRAM = [[10 * math.cos(math.pi / 2 + k * 4 * math.pi / 5), 10 * math.sin(math.pi / 2 + k * 4 * math.pi / 5)]
             for k in range(5)]


@pytest.mark.parametrize("polygon, rule", [
    (PENTAGRAM, "world.geofence.polygon: edges 0-1 and 2-3 cross (expected a simple polygon"),
    ([[0, 0], [0, 0], [0, 0]], "world.geofence.polygon: vertices 0 and 1 are the same point (0, 0)"),
    ([[0, 0], [5, 0], [10, 0]], "world.geofence.polygon: has zero area: all its vertices lie on one line"),
    ([[0, 0], [math.nan, 0], [0, 10]], "world.geofence.polygon: vertex 1 has a non-finite coordinate (nan, 0)"),
    ([[0, 0], [10, 0], [10, 10], [0, 10], [10, 0]], "world.geofence.polygon: vertices 1 and 4 are the same point"),
])
def test_a_geofence_must_be_a_simple_polygon(base, polygon, rule):
    base["world"]["geofence"]["polygon"] = polygon
    err = error_of(base)
    assert err.path == "world.geofence.polygon" and str(err).startswith(rule)


def test_a_nan_vertex_in_yaml_is_refused(tmp_path):
    text = EXAMPLE.read_text().replace("polygon: [[-10, -10], [50, -10]", "polygon: [[-10, -10], [.nan, -10]")
    assert ".nan" in text
    (tmp_path / "c.yaml").write_text(text)
    with pytest.raises(ConfigError, match=r"^world\.geofence\.polygon: vertex 1 has a non-finite coordinate"):
        load_config(tmp_path / "c.yaml")


def _degrees(origin, local):
    import pymap3d

    return [list(pymap3d.enu2geodetic(x, y, 0.0, origin["lat_deg"], origin["lon_deg"], origin["alt_m"])[:2])
            for x, y in local]


def test_a_geodetic_geofence_must_be_simple_once_projected(base):
    origin = base["world"]["origin"]
    base["world"]["geofence"].update(frame="geodetic", polygon=_degrees(origin, PENTAGRAM))
    err = error_of(base)
    assert err.path == "world.geofence.polygon"
    assert str(err).startswith("world.geofence.polygon: edges 0-1 and 2-3 cross (expected a simple polygon")
    base["world"]["geofence"]["polygon"] = [[-35.36, 149.16], [math.nan, 149.17], [-35.37, 149.17]]
    assert str(error_of(base)).startswith("world.geofence.polygon: vertex 1 (nan, 149.17) is not a latitude")
    base["world"]["geofence"]["polygon"] = [[-35.36, 149.16], [-135.36, 149.17], [-35.37, 149.17]]
    assert error_of(base).path == "world.geofence.polygon"


def test_a_geodetic_geofence_across_the_antimeridian_is_valid(base):
    origin = {"lat_deg": 0.0, "lon_deg": 180.0, "alt_m": 0.0}
    base["world"]["origin"] = origin
    base["world"]["geofence"].update(frame="geodetic", polygon=_degrees(origin, [[-10, -10], [50, -10], [50, 40],
                                                                                 [-10, 40]]))
    assert {round(p[1]) for p in base["world"]["geofence"]["polygon"]} == {180, -180}
    assert parse_config(base).world.geofence.frame == "geodetic"


@pytest.mark.parametrize("key, value", [("lat_deg", math.nan), ("lon_deg", math.inf), ("alt_m", math.nan),
                                        ("geoid_separation_m", math.nan), ("geoid_separation_m", 470.0)])
def test_the_origin_must_be_finite_and_plausible(base, key, value):
    base["world"]["origin"][key] = value
    err = error_of(base)
    assert err.path == f"world.origin.{key}" and str(err).startswith(f"world.origin.{key}: bad value")


def test_the_origin_altitude_is_amsl_with_a_geoid_separation(base):
    cfg = parse_config(base)
    assert cfg.world.origin.geoid_separation_m == 0.0
    base["world"]["origin"]["geoid_separation_m"] = 19.5
    assert parse_config(base).world.origin.geoid_separation_m == 19.5


def test_manual_autonomy_needs_real_time(base):
    base["run"].update(autonomy="manual", clock="virtual")
    err = error_of(base)
    assert err.path == "run.autonomy" and "real time" in str(err)


def test_non_mapping_data():
    for data in ([1, 2], "text", 3, None):
        err = error_of(data)
        assert "must be a mapping" in str(err)
        assert isinstance(err, HailError)


# -- files ----------------------------------------------------------------------------


def test_invalid_yaml_gives_the_line():
    with pytest.raises(ConfigError) as info:
        load_config(DATA / "invalid_yaml.yaml")
    msg = str(info.value)
    assert "invalid_yaml.yaml is not valid YAML" in msg
    assert "line 6" in msg


def test_yaml_with_a_tab_gives_the_line(tmp_path):
    f = tmp_path / "tab.yaml"
    f.write_text("run:\n  duration_s: 5\n\tseed: 1\n")
    with pytest.raises(ConfigError, match=r"not valid YAML at line 3"):
        load_config(f)


def test_non_mapping_file():
    with pytest.raises(ConfigError, match="must be a mapping, not list"):
        load_config(DATA / "not_a_mapping.yaml")


def test_empty_file(tmp_path):
    f = tmp_path / "empty.yaml"
    f.write_text("")
    with pytest.raises(ConfigError, match="must be a mapping"):
        load_config(f)


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError) as info:
        load_config(tmp_path / "nope.yaml")
    assert "cannot read" in str(info.value) and "nope.yaml" in str(info.value)
    assert "No such file" in str(info.value)


def test_directory_instead_of_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path)


def test_unknown_driver_file():
    with pytest.raises(ConfigError, match=r"^vehicles\[1\]\.driver: unknown driver 'simm' \(expected one of: crazyflie, mavsdk, mock, sim\)$"):
        load_config(DATA / "unknown_driver.yaml")


# -- defaults and overrides ------------------------------------------------------------


def test_defaults_merging():
    cfg = load_config(DATA / "defaults.yaml")
    a, b, c = cfg.vehicles
    assert [cfg.driver_of(v) for v in (a, b, c)] == ["mock", "mock", "sim"]
    assert cfg.options_of(a) == {"telemetry_period_s": 0.25, "climb_rate_m_s": 3.0}
    assert cfg.options_of(b) == {"telemetry_period_s": 0.25, "climb_rate_m_s": 1.5}  # the vehicle's own wins
    assert cfg.options_of(c) == {"telemetry_period_s": 0.25, "climb_rate_m_s": 3.0}


def test_driver_defaults_to_sim(base):
    del base["defaults"]
    cfg = parse_config(base)
    assert {cfg.driver_of(v) for v in cfg.vehicles} == {"sim"}
    assert cfg.options_of(cfg.vehicles[0]) == {}


def test_overrides_by_dotted_key():
    cfg = load_config(EXAMPLE, {"run.duration_s": 60, "run.seed": 7, "defaults.driver": "mock"})
    assert cfg.run.duration_s == 60 and cfg.run.seed == 7
    assert {cfg.driver_of(v) for v in cfg.vehicles} == {"mock"}
    cfg = load_config(EXAMPLE, {"run.log.format": "csv", "world.readiness.max_telemetry_age_s": 2.5})
    assert cfg.run.log.format == "csv" and cfg.world.readiness.max_telemetry_age_s == 2.5


def test_overrides_are_validated():
    with pytest.raises(ConfigError) as info:
        load_config(EXAMPLE, {"run.duration_s": -3})
    assert info.value.path == "run.duration_s"
    with pytest.raises(ConfigError, match=r"^defaults\.driver: unknown driver 'nope'"):
        load_config(EXAMPLE, {"defaults.driver": "nope"})


def test_overrides_on_a_non_mapping_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="must be a mapping"):
        load_config(DATA / "not_a_mapping.yaml", {"defaults.driver": "mock"})
    f = tmp_path / "run_is_a_number.yaml"
    f.write_text("run: 5\nvehicles: [{id: a}]\nalgorithm: {name: patrol}\n")
    with pytest.raises(ConfigError) as info:
        load_config(f, {"run.duration_s": 3})
    assert info.value.path == "run"


def test_defaults_for_omitted_sections(base):
    del base["world"]
    cfg = parse_config(base)
    assert cfg.world.geofence is None
    assert math.isinf(cfg.world.limits.max_speed_m_s)
    assert cfg.world.readiness.max_telemetry_age_s == 1.0
    assert cfg.run.launch.altitude_m == 10.0


def test_ground_nodes_keep_algorithm_specific_attributes(base):
    base["ground_nodes"] = [{"id": "g1", "position": [10, 20, 0], "rate_pkt_s": 4}]
    cfg = parse_config(copy.deepcopy(base))
    g = cfg.ground_nodes[0]
    assert g.id == "g1" and g.position == (10.0, 20.0, 0.0) and g.rate_pkt_s == 4
    base["ground_nodes"] = [{"id": "g1"}]
    assert error_of(base).path == "ground_nodes[0].position"


# -- hostile files: bounded work, one error each ------------------------------------------

ALIAS_BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{c}: &{c} [{', '.join([f'*{p}'] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi"))


@pytest.mark.parametrize("content, fragment", [
    (b"run: {duration_s: 5}\nname: \xff\xfe\n", "is not UTF-8 text (byte 27 is 0xff)"),
    (b"a: " + b"[" * 5000 + b"]" * 5000, "nested deeper than 64 levels"),
    (b"run: {seed: " + b"9" * 5000 + b"}\n", "an integer of 5000 digits"),
    (ALIAS_BOMB.encode(), "expands to more than 100,000 values"),
    (b"run: {duration_s: 5}\nworld: {}\nrun: {seed: 1}\n", "line 3, column 1: duplicate key 'run' (first at line 1)"),
    (b"run:\n  seed: 1\n  seed: 2\n", "line 3, column 3: duplicate key 'seed' (first at line 2)"),
    (b"x" * 1_000_001, "is larger than 1,000,000 bytes"),
])
def test_a_hostile_file_is_one_short_error(tmp_path, content, fragment):
    f = tmp_path / "c.yaml"
    f.write_bytes(content)
    with pytest.raises(ConfigError) as info:
        load_config(f)
    assert fragment in str(info.value) and len(str(info.value)) < 300
    assert len(errors_of(info.value)) == 1


def test_a_device_is_read_only_up_to_the_bound():
    with pytest.raises(ConfigError, match="larger than 1,000,000 bytes"):
        load_config("/dev/zero")


def test_merge_keys_and_small_aliases_still_work(tmp_path):
    f = tmp_path / "c.yaml"
    text = EXAMPLE.read_text().replace("defaults:\n  driver: sim", "defaults: &d\n  driver: sim")
    f.write_text(text + "\nx_extra: {<<: *d}\n")
    err = pytest.raises(ConfigError, load_config, f).value
    assert [e.path for e in errors_of(err)] == ["x_extra"]  # the alias expanded; only the unknown key is wrong


# -- values that would validate and then fail, hang or run nonsense --------------------------


@pytest.mark.parametrize("mutate, path, fragment", [
    (lambda d: d["vehicles"][1].update(start=[100, 0, 0]), "vehicles[1].start", "outside world.geofence"),
    (lambda d: d["vehicles"][0].update(start=[0, 0, 31]), "vehicles[0].start", "above world.geofence"),
    (lambda d: d["vehicles"][0].update(start=[math.nan, 0, 0]), "vehicles[0].start[0]", "finite"),
    (lambda d: d["vehicles"][0].update(start=[0, math.inf, 0]), "vehicles[0].start[1]", "finite"),
    (lambda d: d.update(ground_nodes=[{"id": "u", "position": [0, 0, math.nan]}]), "ground_nodes[0].position[2]",
     "finite"),
    (lambda d: d["run"]["launch"].update(altitude_m=29.0), "run.launch.altitude_m", "altitude band"),
    (lambda d: d["run"]["launch"].update(altitude_m=40.0), "run.launch.altitude_m", "altitude band"),
    (lambda d: d["run"].update(duration_s=math.inf), "run.duration_s", "less than or equal to 10000000"),
    (lambda d: d["run"].update(duration_s=1e-300), "run.duration_s", "greater than or equal to 1"),
    (lambda d: d["run"]["launch"].update(stagger_s=1e300), "run.launch.stagger_s", "less than or equal to 86400"),
    (lambda d: d["run"].update(seed=-1), "run.seed", "greater than or equal to 0"),
    (lambda d: d["run"].update(seed=2**64), "run.seed", "less than or equal to"),
    (lambda d: d["run"].update(log={"dir": ""}), "run.log.dir", "at least 1 character"),
    (lambda d: d["world"]["geofence"].update(polygon=[[0, 0], [1e200, 0], [0, 1e200]]), "world.geofence.polygon",
     "farther than 1e+07 m"),
    (lambda d: d["world"]["comms"].update(association_delay_s=1e300) if "comms" in d["world"]
     else d["world"].update(comms={"association_delay_s": 1e300}), "world.comms.association_delay_s",
     "less than or equal"),
])
def test_a_value_that_would_fail_the_run_is_refused(base, mutate, path, fragment):
    mutate(base)
    errors = errors_of(error_of(base))
    assert [e.path for e in errors] == [path] and fragment in str(errors[0]), [str(e) for e in errors]


def test_the_example_starts_and_launches_inside_its_fence(base):
    parse_config(base)  # the rules above do not refuse a good configuration


def test_the_patrol_speed_must_respect_the_world_limit(base):
    base["algorithm"]["params"]["speed_m_s"] = 6.0  # world.limits.max_speed_m_s: 5
    errors = errors_of(error_of(base))
    assert [e.path for e in errors] == ["algorithm.params.speed_m_s"] and "max_speed_m_s" in str(errors[0])


@pytest.mark.parametrize("params, path", [
    ({"waypoints": [[0, 0], [0, 0]]}, "algorithm.params.waypoints"),
    ({"waypoints": [[0, 0], [0, 0], [1, 1], [1, 1]]}, "algorithm.params.waypoints"),
    ({"waypoints": [[0, 0], [math.nan, 0]]}, "algorithm.params.waypoints[1][0]"),
    ({"tolerance_m": math.inf}, "algorithm.params.tolerance_m"),
    ({"tolerance_m": math.nan}, "algorithm.params.tolerance_m"),
    ({"speed_m_s": math.inf}, "algorithm.params.speed_m_s"),
    ({"leg_timeout_s": math.inf}, "algorithm.params.leg_timeout_s"),
    ({"gate_retry_s": 1e300}, "algorithm.params.gate_retry_s"),
])
def test_patrol_parameters_that_would_livelock_are_refused(base, params, path):
    base["algorithm"]["params"].update(params)
    errors = errors_of(error_of(base))
    assert [e.path for e in errors] == [path], [str(e) for e in errors]


STIGMERGY = ROOT / "examples" / "stigmergy.yaml"


@pytest.mark.parametrize("mutate, fragment", [
    (lambda d: d["world"]["comms"].update(range_m=3.0), "world.comms.range_m (3) must be below half"),
    (lambda d: d["algorithm"]["params"].update(arrival_tolerance_m=4.0), "arrival_tolerance_m (4) must be below"),
    (lambda d: d["algorithm"]["params"].update(s_max=0.6), "s_max (0.6) is above world.limits.max_speed_m_s"),
    (lambda d: d["ground_nodes"][1].update(position=[0, 0, 0]), "simple polygon"),
    (lambda d: d.pop("ground_nodes"), "stigmergy needs ground_nodes"),
    (lambda d: d.update(ground_nodes=d["ground_nodes"][:1]), "at least three (got 1)"),
    (lambda d: d["algorithm"]["params"].update(initial_speeds=[0.2]), "initial_speeds has 1 entries for 2"),
    (lambda d: d["algorithm"]["params"].update(initial_speeds=[0.2, 9]), "initial_speeds must lie in"),
])
def test_stigmergy_parameters_that_could_not_run_are_refused(mutate, fragment):
    data = yaml.safe_load(STIGMERGY.read_text())
    parse_config(data)
    mutate(data)
    errors = errors_of(error_of(data))
    assert [e.path for e in errors] == ["algorithm.params"] and fragment in str(errors[0]), [str(e) for e in errors]
    assert "bad value" not in str(errors[0])


@pytest.mark.parametrize("key, value", [("s_min", math.inf), ("s_max", math.nan), ("decay_s", math.inf),
                                        ("packet_period_s", 1e-9), ("leg_timeout_s", math.inf),
                                        ("exchange_retry_s", 1e300)])
def test_stigmergy_parameters_must_be_finite_and_bounded(key, value):
    data = yaml.safe_load(STIGMERGY.read_text())
    data["algorithm"]["params"][key] = value
    paths = [e.path for e in errors_of(error_of(data))]
    assert f"algorithm.params.{key}" in paths, paths


def test_virtual_time_with_a_real_time_driver_is_refused_at_validation(base):
    base["run"]["clock"] = "virtual"
    base["defaults"]["driver"] = "mavsdk"
    for v in base["vehicles"]:
        v["address"] = "udpin://0.0.0.0:14540"
    errors = errors_of(error_of(base))
    assert [e.path for e in errors] == ["run.clock"] and "mavsdk is real-time" in str(errors[0])


def test_only_the_vehicles_that_take_off_need_a_launch_layer_inside_the_band():
    def cfg(starts):
        return {"world": {"geofence": {"polygon": [[-50, -50], [50, -50], [50, 50], [-50, 50]],
                                       "altitude_min_m": 0, "altitude_max_m": 20}},
                "vehicles": [{"id": f"v{i}", "start": s} for i, s in enumerate(starts)],
                "algorithm": {"name": "patrol", "params": {"waypoints": [[0, 0], [10, 0]], "speed_m_s": 1}},
                "run": {"duration_s": 10, "launch": {"altitude_m": 10, "separation_m": 2}}}

    # ten airborne vehicles keep their altitudes: layers 10..28 m are never flown
    parse_config(cfg([[i, 0, 5 + i] for i in range(10)]))
    # the first vehicle takes off from the ground: it would climb to 28 m, above the band
    with pytest.raises(ConfigError) as err:
        parse_config(cfg([[0, 0, 0]] + [[i, 0, 5 + i] for i in range(1, 10)]))
    assert "the launch layers (28 to 28 m)" in str(err.value) and err.value.path == "run.launch.altitude_m"


def test_world_safety_defaults(base):
    s = parse_config(base).world.safety
    assert (s.enabled, s.fence_margin_m, s.fence_for_s, s.speed_margin_m_s, s.speed_for_s, s.recovery_inset_m,
            s.recovery_speed_m_s, s.resume) == (True, 0.0, 0.3, 0.3, 1.0, 1.0, 1.0, True)


@pytest.mark.parametrize("key, value, expectation", [
    ("fence_margin_m", -0.1, "greater than or equal to 0"),
    ("fence_for_s", math.nan, "finite number"),
    ("speed_margin_m_s", math.inf, "finite number"),
    ("speed_for_s", 1e9, "less than or equal to 86400"),
    ("recovery_speed_m_s", 0, "greater than 0"),
    ("recovery_inset_m", "far", "valid number"),
    ("resume", "perhaps", "valid boolean"),
])
def test_world_safety_is_validated(base, key, value, expectation):
    base["world"]["safety"] = {key: value}
    err = error_of(base)
    assert err.path == f"world.safety.{key}"
    assert expectation in str(err)


def test_world_safety_unknown_key_lists_the_known_ones(base):
    base["world"]["safety"] = {"fence_marign_m": 1.0}
    err = error_of(base)
    assert err.path == "world.safety.fence_marign_m" and "fence_margin_m" in str(err) and "resume" in str(err)
