"""The installed names: every source package is listed in pyproject under its import name."""

from __future__ import annotations

import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_every_package_folder_is_installed_under_its_mapped_name():
    tool = _pyproject()["tool"]["setuptools"]
    mapping = tool["package-dir"]
    expected = set()
    for name, folder in mapping.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder).parts
            expected.add(".".join((name, *rel)))
    assert set(tool["packages"]) == expected


def test_no_top_level_drivers_or_algorithms_name_is_installed():
    tool = _pyproject()["tool"]["setuptools"]
    tops = {p.split(".")[0] for p in tool["packages"]}
    assert tops == {"hail", "hail_drivers", "hail_algorithms"}


def test_entry_points_name_the_installed_modules():
    eps = _pyproject()["project"]["entry-points"]
    targets = [t for group in eps.values() for t in group.values()]
    assert targets and all(t.split(":")[0].split(".")[0] in {"hail", "hail_drivers", "hail_algorithms"}
                           for t in targets)


def test_the_installed_names_import_from_outside_the_checkout(tmp_path):
    # From another folder the checkout's own drivers/ and algorithms/ are not on the path.
    import subprocess

    code = "import hail_drivers.sim, hail_algorithms.stigmergy, importlib.util as u; " \
           "print(u.find_spec('drivers'), u.find_spec('algorithms'))"
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["None", "None"]
