"""The layers: hail/ imports neither drivers/ nor algorithms/; drivers/ never import algorithms/;
algorithms/ import no driver and never read a wall clock."""

from __future__ import annotations

import ast
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HAIL_FILES = sorted((ROOT / "hail").rglob("*.py"))
DRIVER_FILES = sorted((ROOT / "drivers").rglob("*.py"))
ALGORITHM_FILES = sorted((ROOT / "algorithms").rglob("*.py"))

WALL_CLOCK_CALLS = {
    ("time", "time"), ("time", "time_ns"), ("time", "sleep"), ("time", "monotonic"), ("time", "monotonic_ns"),
    ("time", "perf_counter"), ("time", "perf_counter_ns"), ("time", "process_time"), ("time", "localtime"),
    ("time", "gmtime"), ("time", "ctime"), ("datetime", "now"), ("datetime", "utcnow"), ("datetime", "today"),
    ("date", "today"),
}
VENDOR_LIBS = {"mavsdk", "pymavlink", "cflib"}
# folder -> the import name it is installed under (pyproject's package-dir)
INSTALLED_AS = {"drivers": "hail_drivers", "algorithms": "hail_algorithms"}
DRIVERS, ALGORITHMS = "hail_drivers", "hail_algorithms"


def _module_of(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    parts[0] = INSTALLED_AS.get(parts[0], parts[0])
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_modules(source: str, module: str, is_package: bool) -> list[tuple[int, str]]:
    """Every module an import statement names (relative imports resolved), plus string arguments of
    ``importlib.import_module`` / ``__import__``."""
    tree = ast.parse(source)
    package = module if is_package else module.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                prefix = ".".join(base)
                target = f"{prefix}.{node.module}" if node.module else prefix
            else:
                target = node.module or ""
            out.append((node.lineno, target))
            out += [(node.lineno, f"{target}.{a.name}") for a in node.names]
        elif isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            if name in ("import_module", "__import__") and node.args and isinstance(node.args[0], ast.Constant) \
                    and isinstance(node.args[0].value, str):
                out.append((node.lineno, node.args[0].value))
    return out


def wall_clock_uses(source: str) -> list[tuple[int, str]]:
    """``time.*``/``datetime.now``-style calls and imports of the clock functions themselves."""
    tree = ast.parse(source)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.value, (ast.Name, ast.Attribute)):
            owner = node.value.id if isinstance(node.value, ast.Name) else node.value.attr
            if (owner, node.attr) in WALL_CLOCK_CALLS:
                found.append((node.lineno, f"{owner}.{node.attr}"))
        elif isinstance(node, ast.ImportFrom) and node.module in ("time", "datetime"):
            for a in node.names:
                if (node.module, a.name) in WALL_CLOCK_CALLS or a.name in ("datetime", "date"):
                    found.append((node.lineno, f"from {node.module} import {a.name}"))
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name in ("time", "datetime"):
                    found.append((node.lineno, f"import {a.name}"))
    return found


def _top(name: str) -> str:
    return name.split(".")[0]


def violations(files, forbidden: set[str]) -> list[str]:
    out = []
    for f in files:
        mod = _module_of(f)
        for line, name in imported_modules(f.read_text(), mod, f.name == "__init__.py"):
            if _top(name) in forbidden:
                out.append(f"{f.relative_to(ROOT)}:{line} imports {name}")
    return out


# -- the scanners themselves can fail ---------------------------------------------------


def test_import_scanner_sees_every_form():
    src = textwrap.dedent("""
        import hail_drivers.sim
        from hail_algorithms import patrol
        from .. import config
        import importlib
        importlib.import_module("hail_drivers.px4")
        def f():
            import hail_algorithms.x as y
    """)
    names = {n for _, n in imported_modules(src, "hail.testing.mock", False)}
    assert {"hail_drivers.sim", "hail_algorithms", "hail_algorithms.patrol", "hail.config", "hail_drivers.px4", "hail_algorithms.x"} <= names
    names = {n for _, n in imported_modules("from . import errors\nfrom .types import Vec3", "hail", True)}
    assert {"hail.errors", "hail.types", "hail.types.Vec3"} <= names


def test_wall_clock_scanner_sees_every_form():
    src = textwrap.dedent("""
        import time
        import datetime
        from time import monotonic
        from datetime import datetime as dt
        t = time.time(); time.sleep(1); time.perf_counter()
        d = datetime.datetime.now()
        loop_time = ctx.loop.time()   # not a wall clock
    """)
    found = {what for _, what in wall_clock_uses(src)}
    assert {"import time", "import datetime", "from time import monotonic", "from datetime import datetime",
            "time.time", "time.sleep", "time.perf_counter", "datetime.now"} <= found
    assert not any("loop" in f for f in found)
    assert wall_clock_uses("from hail import clock\nawait clock.sleep(1)\nclock.now()") == []


# -- the layers ------------------------------------------------------------------------


def test_the_tree_is_there():
    assert len(HAIL_FILES) > 15 and DRIVER_FILES and ALGORITHM_FILES
    assert ROOT / "hail" / "testing" / "mock.py" in HAIL_FILES


def test_hail_imports_neither_drivers_nor_algorithms_statically():
    assert violations(HAIL_FILES, {DRIVERS, ALGORITHMS, "drivers", "algorithms"}) == []


def test_hail_imports_neither_drivers_nor_algorithms_at_runtime():
    code = """
        import importlib, pkgutil, sys
        import hail, hail.cli, hail.testing, hail.runner, hail.console, hail.config, hail.registry
        import hail.testing.pytest_plugin
        for m in pkgutil.walk_packages(hail.__path__, "hail."):
            importlib.import_module(m.name)
        # Using the SDK without running a plugin must not pull one in either.
        hail.cli.build_parser()
        hail.registry.names(hail.registry.DRIVERS)
        hail.parse_config({"vehicles": [{"id": "a"}], "algorithm": {"name": "x"}, "run": {"duration_s": 1}},
                          check_plugins=False)
        loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("hail_drivers", "hail_algorithms", "drivers", "algorithms"))
        print("hail modules:", len([m for m in sys.modules if m.startswith("hail")]))
        print("offenders:", loaded)
        sys.exit(1 if loaded else 0)
    """
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "offenders: []" in proc.stdout
    count = int(proc.stdout.split("hail modules:")[1].split()[0])
    assert count >= len(HAIL_FILES) - 1  # really imported them all


def test_hail_does_not_import_vendor_libraries():
    assert violations(HAIL_FILES, VENDOR_LIBS) == []


def test_drivers_never_import_algorithms():
    assert violations(DRIVER_FILES, {ALGORITHMS, "algorithms"}) == []


def test_algorithms_import_no_driver_and_no_vendor_library():
    assert violations(ALGORITHM_FILES, {DRIVERS, "drivers"} | VENDOR_LIBS) == []


@pytest.mark.parametrize("path", ALGORITHM_FILES, ids=lambda p: p.name)
def test_algorithms_never_read_a_wall_clock(path):
    assert wall_clock_uses(path.read_text()) == []


def _module_level_imports(path: Path) -> set[str]:
    """What a module imports when it is imported: top-level statements only (not inside a function, not
    under ``if TYPE_CHECKING``)."""
    tree = ast.parse(path.read_text())
    mod = _module_of(path)
    found: set[str] = set()
    for node in tree.body:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            found |= {name for _, name in imported_modules(ast.unparse(node), mod, path.name == "__init__.py")}
    return found


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if state.get(nxt) is None and (found := visit(nxt)):
                return found
        state[node] = 2
        stack.pop()
        return None

    for node in sorted(graph):
        if state.get(node) is None and (found := visit(node)):
            return found
    return None


def test_the_cycle_finder_can_fail():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_nothing_in_hail_imports_in_a_circle():
    """Module-level imports between hail's own modules form no cycle (a package's ``__init__``
    re-exporting its modules is not counted: it is what importing the package means)."""
    modules = {_module_of(f): f for f in HAIL_FILES}
    graph: dict[str, set[str]] = {}
    for mod, path in modules.items():
        if path.name == "__init__.py":
            continue
        deps = set()
        for name in _module_level_imports(path):
            while name and name not in modules:  # "hail.types.Vec3" -> "hail.types"
                name = name.rpartition(".")[0]
            if name and name != mod and modules[name].name != "__init__.py":
                deps.add(name)
        graph[mod] = deps
    assert _cycle(graph) is None, f"import cycle: {' -> '.join(_cycle(graph))}"
    # and no type-only import standing in for one either
    assert not [f for f in HAIL_FILES if "TYPE_CHECKING" in f.read_text()]
