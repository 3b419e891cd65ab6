"""Drivers and algorithms found by name: entry points (lazily), ``module:Class`` paths, ``register()``."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from importlib import metadata

import pytest

from hail import Algorithm, ConfigError, PluginNotFound, registry
from hail.driver import Driver
from hail.testing import MockDriver


@pytest.fixture
def clean_registry():
    """Undo any register() a test makes."""
    local = {g: dict(v) for g, v in registry._local.items()}
    loaded = dict(registry._loaded)
    yield
    for g, v in local.items():
        registry._local[g].clear()
        registry._local[g].update(v)
    registry._loaded.clear()
    registry._loaded.update(loaded)


def run_python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=60)


def test_installed_names():
    assert {"sim", "mock"} <= set(registry.names(registry.DRIVERS))
    assert "patrol" in registry.names(registry.ALGORITHMS)
    assert registry.names(registry.DRIVERS) == sorted(registry.names(registry.DRIVERS))


def test_entry_points_load_the_right_classes():
    from hail_algorithms.patrol import Patrol
    from hail_drivers.sim import SimDriver

    assert registry.load_driver("sim") is SimDriver
    assert registry.load_driver("mock") is MockDriver
    assert registry.load_algorithm("patrol") is Patrol
    assert issubclass(SimDriver, Driver) and SimDriver.name == "sim" and SimDriver.virtual
    assert issubclass(Patrol, Algorithm)
    assert registry.load_driver("sim") is registry.load_driver("sim")  # cached


def test_entry_points_are_loaded_lazily():
    """Listing names imports nothing; loading one imports only that plugin."""
    proc = run_python("""
        import sys
        from hail import registry
        names = registry.names(registry.DRIVERS) + registry.names(registry.ALGORITHMS)
        assert {"sim", "mock", "patrol"} <= set(names), names
        before = sorted(m for m in sys.modules if m.split(".")[0] in ("hail_drivers", "hail_algorithms"))
        assert before == [], before
        registry.load_driver("sim")
        assert "hail_drivers.sim" in sys.modules
        assert not any(m.startswith("hail_algorithms") for m in sys.modules), "loading sim imported an algorithm"
        registry.load_algorithm("patrol")
        assert "hail_algorithms.patrol" in sys.modules
        print("ok")
    """)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "ok"


def test_module_class_paths():
    from hail_drivers.sim import SimDriver
    from hail_drivers.sim.driver import SimDriver as Same

    assert registry.load_driver("hail_drivers.sim:SimDriver") is SimDriver
    assert registry.load_driver("hail_drivers.sim.driver:SimDriver") is Same is SimDriver
    assert registry.load_driver("hail.testing.mock:MockDriver") is MockDriver
    # a dotted attribute (experiments are any callable, so any object loads)
    assert registry.load(registry.EXPERIMENTS, "hail_drivers.sim:SimDriver.Options") is SimDriver.Options


@pytest.mark.parametrize("group, name", [
    (registry.DRIVERS, ":"), (registry.DRIVERS, "builtins:print"), (registry.DRIVERS, "json:JSONDecoder"),
    (registry.DRIVERS, "hail_drivers.sim:SimDriver.Options"), (registry.ALGORITHMS, "os:getcwd"),
    (registry.ALGORITHMS, "hail.testing.mock:MockDriver"), (registry.DRIVERS, "os:"), (registry.DRIVERS, ":x"),
    (registry.DRIVERS, "a..b:C"),
])
def test_a_path_must_name_a_driver_or_algorithm_class(group, name):
    with pytest.raises(PluginNotFound) as info:
        registry.load(group, name, "where")
    assert info.value.path == "where" and name in str(info.value)


@pytest.mark.parametrize("name, fragment", [
    ("no_such_module_xyz:Thing", "cannot import 'no_such_module_xyz:Thing'"),
    ("hail_drivers.sim:NoSuchClass", "cannot import 'hail_drivers.sim:NoSuchClass'"),
])
def test_bad_module_paths(name, fragment):
    with pytest.raises(PluginNotFound) as info:
        registry.load_driver(name, "vehicles[3].driver")
    assert info.value.path == "vehicles[3].driver"
    assert fragment in str(info.value)


def test_unknown_names_list_the_known_ones():
    with pytest.raises(PluginNotFound) as info:
        registry.load_driver("simm", "vehicles[1].driver")
    err = info.value
    assert isinstance(err, ConfigError)
    assert err.path == "vehicles[1].driver" and err.value == "simm"
    assert str(err) == f"vehicles[1].driver: unknown driver 'simm' (expected one of: {', '.join(registry.names(registry.DRIVERS))})"
    assert "mock" in str(err) and "sim" in str(err)
    with pytest.raises(PluginNotFound) as info:
        registry.load_algorithm("patrl")
    assert info.value.path == "algorithm.name"
    assert "unknown algorithm 'patrl'" in str(info.value) and "patrol" in str(info.value)


def test_register_adds_a_name(clean_registry):
    class Wander(Algorithm):
        async def run(self, ctx):
            return None

    registry.register(registry.ALGORITHMS, "wander", Wander)
    assert registry.load_algorithm("wander") is Wander
    assert "wander" in registry.names(registry.ALGORITHMS)
    with pytest.raises(PluginNotFound) as info:
        registry.load_algorithm("wandr")
    assert "wander" in str(info.value) and "patrol" in str(info.value)
    assert "wander" not in registry.names(registry.DRIVERS)  # groups are separate


def test_register_overrides_an_entry_point_even_after_it_was_loaded(clean_registry):
    registry.load_driver("mock")

    class MyMock(MockDriver):
        summary = "mine"

    registry.register(registry.DRIVERS, "mock", MyMock)
    assert registry.load_driver("mock") is MyMock


def test_registered_names_work_in_a_config(clean_registry):
    from hail import parse_config

    class Nothing(Algorithm):
        async def run(self, ctx):
            return None

    registry.register(registry.ALGORITHMS, "nothing", Nothing)
    cfg = parse_config({"vehicles": [{"id": "a"}], "algorithm": {"name": "nothing"}, "run": {"duration_s": 5}})
    assert cfg.algorithm.name == "nothing"


def test_installed_entry_point_that_cannot_be_imported(monkeypatch):
    broken = metadata.EntryPoint(name="broken", value="no_such_vendor_lib_xyz.driver:Driver", group=registry.DRIVERS)
    real = registry._entry_points

    def fake(group):
        eps = real(group)
        if group == registry.DRIVERS:
            eps["broken"] = broken
        return eps

    monkeypatch.setattr(registry, "_entry_points", fake)
    assert "broken" in registry.names(registry.DRIVERS)
    with pytest.raises(PluginNotFound) as info:
        registry.load_driver("broken", "vehicles[0].driver")
    assert info.value.path == "vehicles[0].driver"
    assert "installed but cannot be imported" in str(info.value) and "extra" in str(info.value)
    assert (registry.DRIVERS, "broken") not in registry._loaded  # a failed load is not cached
