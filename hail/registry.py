"""Drivers and algorithms found by name, loaded lazily (entry points, like SQLAlchemy dialects).

Groups: ``hail.drivers`` and ``hail.algorithms``. A name may also be a
``package.module:Attribute`` path, so a third party's class works without
packaging; it must name a subclass of ``Driver`` (drivers) or ``Algorithm``
(algorithms). ``register`` adds one in-process (tests, notebooks).
"""

from __future__ import annotations

import importlib
from importlib import metadata
from typing import Any

from .errors import PluginNotFound

DRIVERS = "hail.drivers"
ALGORITHMS = "hail.algorithms"
EXPERIMENTS = "hail.experiments"  # callables main(argv) -> exit code, run by ``hail experiment NAME``
EMULATORS = "hail.emulators"  # callables main(argv) -> exit code, run by ``hail emulate NAME``

_local: dict[str, dict[str, Any]] = {DRIVERS: {}, ALGORITHMS: {}, EXPERIMENTS: {}, EMULATORS: {}}
_loaded: dict[tuple[str, str], Any] = {}


def register(group: str, name: str, obj: Any) -> None:
    _local[group][name] = obj
    _loaded.pop((group, name), None)  # a name loaded before now means the registered object


def _entry_points(group: str) -> dict[str, metadata.EntryPoint]:
    return {ep.name: ep for ep in metadata.entry_points(group=group)}


def names(group: str) -> list[str]:
    return sorted(set(_entry_points(group)) | set(_local[group]))


def _import_path(path: str) -> Any:
    module, _, attr = path.partition(":")
    if not module or not attr:
        raise ImportError("expected package.module:Attribute")
    obj = importlib.import_module(module)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


def _base_class(group: str):
    """The class a plugin of ``group`` must derive from (None: any callable)."""
    if group == DRIVERS:
        from .driver import Driver
        return Driver
    if group == ALGORITHMS:
        from .algorithm import Algorithm
        return Algorithm
    return None


def _checked(group: str, name: str, obj: Any, path: str) -> Any:
    base = _base_class(group)
    if base is not None and not (isinstance(obj, type) and issubclass(obj, base)):
        raise PluginNotFound(path, f"'{name}' is not {'a driver' if group == DRIVERS else 'an algorithm'} class (it is {obj!r:.60})",
                             name, f"a subclass of hail.{base.__name__}")
    return obj


def load(group: str, name: str, path: str = "") -> Any:
    """The class registered as ``name`` in ``group``; ``PluginNotFound`` lists the known names."""
    key = (group, name)
    if key in _loaded:
        return _loaded[key]
    if name in _local[group]:
        obj = _local[group][name]
    elif ":" in name:
        try:
            obj = _import_path(name)
        except Exception as exc:  # importing runs the module's code: any failure is a bad name
            raise PluginNotFound(path, f"cannot import '{name}': {type(exc).__name__}: {exc!s:.100}", name) from None
        obj = _checked(group, name, obj, path)
    else:
        eps = _entry_points(group)
        if name not in eps:
            kind = {DRIVERS: "driver", ALGORITHMS: "algorithm", EXPERIMENTS: "experiment", EMULATORS: "emulator"}[group]
            known = ", ".join(names(group)) or "none"
            raise PluginNotFound(path, f"unknown {kind} '{name}'", name, f"one of: {known}")
        try:
            obj = eps[name].load()
        except ImportError as exc:
            raise PluginNotFound(
                path, f"'{name}' is installed but cannot be imported ({exc}); is its extra installed?", name
            ) from exc
    _loaded[key] = obj
    return obj


def load_driver(name: str, path: str = "driver"):
    return load(DRIVERS, name, path)


def load_algorithm(name: str, path: str = "algorithm.name"):
    return load(ALGORITHMS, name, path)
