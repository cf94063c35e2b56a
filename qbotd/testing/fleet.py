"""The fleet as configured: what ``qbotd sim`` and the daemons run with the default files."""

from __future__ import annotations

from qbotd.behaviors.fleet_modes import FleetSettings, settings_from_config
from qbotd.config.fleet import load_fleet_config
from qbotd.config.robot import load_robot_config


def configured_fleet_settings() -> FleetSettings:
    """The FleetSettings ``qbotd sim`` and the daemons run: the default fleet.toml and robot.toml."""
    fleet, robot = load_fleet_config(None), load_robot_config(None)
    return settings_from_config(
        fleet.encircle, fleet.formation, robot.limits, robot.control.max_linear_mps,
        robot.control.search_rate_radps,
    )
