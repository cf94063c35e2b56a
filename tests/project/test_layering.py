"""The layers of docs/architecture.md are a checked contract: import-linter's contracts in
pyproject.toml hold on the installed layout, and no module imports another that imports it back.

``make test`` runs both checks before pytest (so CI does); these tests run them too, and check that
the checkers really see what they must: the drivers and behaviors that live outside ``qbotd/``, and
imports at every place in a file.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import tomllib
from pathlib import Path
from types import ModuleType

from qbotd.testing.checkout import REPO


def _cycles_tool() -> ModuleType:
    spec = importlib.util.spec_from_file_location("import_cycles", REPO / "tools" / "import_cycles.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_import_contracts_hold_with_no_exceptions() -> None:
    run = subprocess.run([str(REPO / "tools" / "lint-imports.sh")], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    assert " 0 broken" in run.stdout
    options = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["importlinter"]
    assert all("ignore_imports" not in contract for contract in options["contracts"])
    layers = next(c for c in options["contracts"] if c["type"] == "layers")
    assert layers["exhaustive"] is True, "every package of qbotd must sit in a layer"


def test_the_contract_checker_sees_drivers_and_behaviors() -> None:
    """drivers/ and behaviors/ are installed as qbotd.drivers / qbotd.behaviors: the graph the
    contracts are checked on must hold them (plain lint-imports on the repo would not)."""
    subprocess.run([str(REPO / "tools" / "lint-imports.sh")], capture_output=True, timeout=300, check=False)
    probe = (
        "import grimp; g = grimp.build_graph('qbotd');"
        "print(sorted(g.find_modules_directly_imported_by('qbotd.drivers.qbot2.base')));"
        "print(sorted(g.find_modules_directly_imported_by('qbotd.behaviors.modes')))"
    )
    tree = REPO / "build" / "importgraph"
    run = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, cwd=tree, env={"PYTHONPATH": str(tree)}, timeout=120
    )
    assert run.returncode == 0, run.stderr
    base_imports, modes_imports = run.stdout.splitlines()
    assert "qbotd.core.kinematics" in base_imports
    assert "qbotd.core.views" in modes_imports


def test_no_file_level_import_cycle() -> None:
    run = subprocess.run([sys.executable, str(REPO / "tools" / "import_cycles.py")], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout
    assert "no file-level import cycle" in run.stdout


def test_the_cycle_finder_reads_file_level_imports_only(tmp_path: Path) -> None:
    tool = _cycles_tool()
    source = tmp_path / "a.py"
    source.write_text(
        "from typing import TYPE_CHECKING\n"
        "import qbotd.b\n"
        "try:\n    from qbotd import c\nexcept ImportError:\n    pass\n"
        "if TYPE_CHECKING:\n    from qbotd.d import Thing\n"
        "def later():\n    import qbotd.e\n"
    )
    known = {f"qbotd.{n}": source for n in "abcde"}
    assert tool.imports_of("qbotd.a", source, known, False) == {"qbotd.b", "qbotd.c"}
    assert tool.imports_of("qbotd.a", source, known, True) == {"qbotd.b", "qbotd.c", "qbotd.d"}


def test_the_cycle_finder_finds_every_cycle() -> None:
    tool = _cycles_tool()
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set(), "e": {"f"}, "f": {"e"}, "g": {"a"}}
    assert sorted(tool.cycles(graph)) == [["a", "b", "c"], ["e", "f"]]
    assert tool.cycles({"a": {"b"}, "b": set()}) == []
