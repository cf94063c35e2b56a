"""Every time-like or rate-like setting has a safe upper (and lower) bound, with a located error.

An unbounded ``modes.manual_command_expiry_s = 1e9`` disabled the manual dead-man; a
``camera.rate_hz`` of 0.0001 made the stall timeout 20,000 s.  Each of these must be refused by
``qbotd config check`` (exit 2) naming the file and the key.
"""

from __future__ import annotations

import re

import pytest

from qbotd.config.robot import load_robot_config
from qbotd.core.errors import ConfigError
from qbotd.testing.checkout import REPO
from qbotd.testing.cli import run_qbotd

UNSAFE = [
    ("modes.manual_command_expiry_s", 1e9),
    ("modes.detection_timeout_s", 1e9),
    ("modes.target_lost_s", 3600.0),
    ("modes.startup_frame_timeout_s", 1e6),
    ("camera.rate_hz", 0.0001),
    ("camera.frame_timeout_s", 60.0),
    ("control.rate_hz", 0.5),
    ("limits.command_timeout_s", 60.0),
]
DRIVER_UNSAFE = [
    ("qbot2.link_timeout_s", 30.0),
    ("qbot2.guard_timeout_s", 5.0),
]
"""In the QBot2 driver's own table: refused by the driver's own struct (its check_config)."""


@pytest.mark.parametrize(("key", "value"), UNSAFE)
def test_unsafe_timing_is_refused_with_the_key(key: str, value: float) -> None:
    with pytest.raises(ConfigError, match="robot.toml: " + re.escape(key) + ": expected"):
        load_robot_config(REPO / "config" / "robot.toml", [(key, value)])


@pytest.mark.parametrize(("key", "value"), DRIVER_UNSAFE)
def test_unsafe_driver_timing_is_refused_by_the_driver_with_the_key(key: str, value: float) -> None:
    from qbotd.drivers.qbot2.driver import QBot2Driver

    config = load_robot_config(REPO / "config" / "robot.toml", [(key, value), ("robot.driver", "qbot2"), ("camera.kind", "none")])
    with pytest.raises(ConfigError, match="robot.toml: " + re.escape(key) + ": expected"):
        QBot2Driver.check_config(config)
    proc = run_qbotd(["config", "check", "--set", "robot.driver=qbot2", "--set", "camera.kind=none", "--set", f"{key}={value}"])
    assert proc.returncode == 2 and key in proc.stderr, proc.stdout + proc.stderr


def test_the_fleet_peer_timeout_is_bounded() -> None:
    from qbotd.config.fleet import load_fleet_config

    with pytest.raises(ConfigError, match=r"mesh\.peer_timeout_s: expected"):
        load_fleet_config(REPO / "config" / "fleet.toml", [("mesh.peer_timeout_s", 3600.0)])


def test_the_cli_refuses_an_unbounded_dead_man_with_exit_2() -> None:
    proc = run_qbotd(["config", "check", "--set", "modes.manual_command_expiry_s=1e9"])
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "modes.manual_command_expiry_s" in proc.stderr and "Traceback" not in proc.stderr
