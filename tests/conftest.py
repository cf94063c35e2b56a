"""Shared fixtures: paths, and running the real ``qbotd`` CLI as a subprocess."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parent.parent
SHARED = REPO.parent / "shared"
DATA = SHARED / "data"


def configured_fleet_settings() -> Any:
    """The FleetSettings ``qbotd sim`` and the daemons run: the default fleet.toml and robot.toml."""
    from qbotd.behaviors.fleet_modes import settings_from_config
    from qbotd.config.fleet import load_fleet_config
    from qbotd.config.robot import load_robot_config

    fleet, robot = load_fleet_config(None), load_robot_config(None)
    return settings_from_config(
        fleet.encircle, fleet.formation, robot.limits, robot.control.max_linear_mps,
        robot.control.search_rate_radps,
    )


def run_qbotd(
    args: Sequence[str], *, timeout: float = 60.0, env: dict[str, str] | None = None, cwd: Path | None = None
) -> subprocess.CompletedProcess[str]:
    """Run ``python -m qbotd ARGS`` in a real subprocess and capture its output."""
    full_env = {**os.environ, **(env or {})}
    return subprocess.run(
        [sys.executable, "-m", "qbotd", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=full_env,
        cwd=cwd or REPO,
    )


@pytest.fixture
def qbotd_cli():  # type: ignore[no-untyped-def]
    return run_qbotd
