"""Every test module leaves the plugin registry as it found it: a test that registers a driver or an
algorithm by name must not change what a later test sees (``hail validate``'s list of known names)."""

from __future__ import annotations

import pytest

from hail import registry


@pytest.fixture(autouse=True, scope="module")  # module fixtures register too
def _registry_restored():
    local = {group: dict(names) for group, names in registry._local.items()}
    loaded = dict(registry._loaded)
    yield
    for group, names in local.items():
        registry._local[group].clear()
        registry._local[group].update(names)
    registry._loaded.clear()
    registry._loaded.update(loaded)
