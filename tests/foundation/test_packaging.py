"""Packaging: every package directory is listed, and the namespace mapping is what imports see."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

from tests.conftest import REPO

MAPPING = {"qbotd": "qbotd", "qbotd.drivers": "drivers", "qbotd.behaviors": "behaviors"}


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


def test_folders_import_under_the_qbotd_namespace_only(tmp_path: Path) -> None:
    """From a neutral directory, ``qbotd.drivers`` resolves to drivers/ and ``drivers`` does not exist."""
    script = (
        "import importlib.util, qbotd.drivers, qbotd.behaviors\n"
        "print(qbotd.drivers.__file__); print(qbotd.behaviors.__file__)\n"
        "print(importlib.util.find_spec('drivers'), importlib.util.find_spec('behaviors'))\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=tmp_path, timeout=30, check=True)
    drivers_file, behaviors_file, generic = out.stdout.splitlines()
    assert Path(drivers_file).parent == REPO / "drivers"
    assert Path(behaviors_file).parent == REPO / "behaviors"
    assert generic == "None None"
