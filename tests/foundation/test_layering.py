"""The data-flow rules of docs/architecture.md, checked on the source: each folder owns one step.

Perception, estimation and behaviors are pure processing (no asyncio, no sockets, no daemon), so
the daemon and the offline tools run the same code; drivers talk to hardware or the fake world and
nothing else; nothing downstream is imported upstream.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.conftest import REPO

PURE_FORBIDDEN = ("asyncio", "zmq", "socket", "serial", "qbotd.daemon", "qbotd.mesh.node", "qbotd.cli", "qbotd.sim", "qbotd.telemetry")

RULES: dict[str, tuple[str, ...]] = {
    "qbotd/perception": (*PURE_FORBIDDEN, "qbotd.world", "qbotd.estimation", "qbotd.behaviors", "qbotd.drivers.fake", "qbotd.drivers.qbot2"),
    "qbotd/estimation": (*PURE_FORBIDDEN, "qbotd.world", "qbotd.behaviors", "qbotd.drivers.fake", "qbotd.drivers.qbot2"),
    "behaviors": (*PURE_FORBIDDEN, "qbotd.world", "qbotd.drivers.fake", "qbotd.drivers.qbot2"),
    "drivers": ("qbotd.perception.pipeline", "qbotd.estimation", "qbotd.behaviors.modes", "qbotd.daemon", "qbotd.mesh", "qbotd.cli", "qbotd.sim", "qbotd.telemetry"),
    # The hardware driver talks to the hardware only: nothing of the fake world or its driver.
    "drivers/qbot2": ("qbotd.world", "qbotd.drivers.fake"),
}


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), str(path))
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.extend(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append(node.module)
    return names


@pytest.mark.parametrize("folder", sorted(RULES))
def test_folder_imports_only_what_its_step_may_use(folder: str) -> None:
    violations = []
    for path in sorted((REPO / folder).rglob("*.py")):
        for name in _imports(path):
            for banned in RULES[folder]:
                if name == banned or name.startswith(banned + "."):
                    violations.append(f"{path.relative_to(REPO)} imports {name}")
    assert not violations, "\n".join(violations)


def test_the_checker_sees_imports() -> None:
    """The rule engine itself: a module known to use asyncio is found to import it."""
    assert "asyncio" in _imports(REPO / "qbotd" / "daemon" / "app.py")
