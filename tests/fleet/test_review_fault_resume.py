"""A safety fault is not lifted by the fleet: after a wheel drop the robot stays in fault until an
operator acts, even when the shared estimate is fresh and the sensor has cleared."""

from __future__ import annotations

from pathlib import Path

import pytest

from qbotd.config.fleet import load_fleet_config
from qbotd.sim.daemons import run_daemons
from qbotd.sim.fleet import SimOptions
from tests.conftest import REPO

pytestmark = pytest.mark.slow


def test_wheel_drop_fault_is_not_resumed_into_encircle(tmp_path: Path) -> None:
    scenario = tmp_path / "drop.toml"
    scenario.write_text(
        (REPO / "config" / "scenarios" / "demo-static.toml").read_text()
        + '\n[[events]]\nt_s = 8.0\nrobot = "qbot1"\nkind = "wheel_drop"\nside = "left"\nduration_s = 0.5\n'
    )
    opts = SimOptions(behavior="encircle", robots=3, duration_s=14.0, settle_s=10.0, scenario=str(scenario))
    result = run_daemons(opts, load_fleet_config())
    assert result.modes["qbot1"] == "fault"
    assert result.modes["qbot2"] == result.modes["qbot3"] == "encircle"
