"""Packaging: every package directory is listed, every data file in one ships, and the namespace
mapping is what imports see (the built wheel itself: tests/foundation/test_wheel.py)."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path, PurePosixPath

from qbotd.testing.checkout import REPO

MAPPING = {"qbotd": "qbotd", "qbotd.drivers": "drivers", "qbotd.behaviors": "behaviors", "qbotd.defaults": "config"}


def _package_dirs() -> set[str]:
    found = set()
    for prefix, folder in MAPPING.items():
        root = REPO / folder
        for init in root.rglob("__init__.py"):
            rel = init.parent.relative_to(root).parts
            found.add(".".join((prefix, *rel)))
    return found


def test_every_package_is_listed_in_pyproject() -> None:
    config = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert config["package-dir"] == MAPPING
    missing = _package_dirs() - set(config["packages"])
    assert not missing, f"add to [tool.setuptools] packages: {sorted(missing)}"


def _package_data_globs() -> list[str]:
    setuptools = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    globs: list[str] = setuptools["package-data"]["*"]
    return globs


def test_every_data_file_in_a_package_folder_ships() -> None:
    """A tracked non-Python file under a package folder (a config, a scenario, a model) matches a
    package-data glob, so the wheel carries it; extend the globs in pyproject.toml for a new kind."""
    tracked = subprocess.run(
        ["git", "ls-files", *MAPPING.values()], capture_output=True, text=True, cwd=REPO, timeout=30, check=True
    ).stdout.split()
    data = [PurePosixPath(p) for p in tracked if not p.endswith(".py")]
    assert PurePosixPath("config/robot.toml") in data

    def shipped(path: PurePosixPath) -> bool:
        rel = PurePosixPath(*path.parts[1:])  # relative to its top-level package folder
        return any(rel.match(glob) or (glob.startswith("**/") and rel.match(glob[3:])) for glob in _package_data_globs())

    missing = [str(p) for p in data if not shipped(p)]
    assert not missing, f"not matched by [tool.setuptools.package-data] (add a glob): {missing}"


def test_folders_import_under_the_qbotd_namespace_only(tmp_path: Path) -> None:
    """From a neutral directory, ``qbotd.drivers`` resolves to drivers/ and ``drivers`` does not exist."""
    script = (
        "import importlib.util, qbotd.drivers, qbotd.behaviors, qbotd.defaults\n"
        "print(qbotd.drivers.__file__); print(qbotd.behaviors.__file__); print(qbotd.defaults.__file__)\n"
        "print(importlib.util.find_spec('drivers'), importlib.util.find_spec('behaviors'), importlib.util.find_spec('config'))\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=tmp_path, timeout=30, check=True)
    drivers_file, behaviors_file, defaults_file, generic = out.stdout.splitlines()
    assert Path(drivers_file).parent == REPO / "drivers"
    assert Path(behaviors_file).parent == REPO / "behaviors"
    assert Path(defaults_file).parent == REPO / "config"
    assert generic == "None None None"
