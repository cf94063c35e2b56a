"""Typed, immutable, validated configuration loaded from TOML (``config/*.toml``).

``load_robot_config`` / ``load_fleet_config`` read a file once into frozen ``msgspec.Struct``s.
Any problem (missing file, TOML syntax, wrong type, out-of-range value, unknown key) raises
``ConfigError`` whose message names the file, the key path and what was expected.
"""

from qbotd.config.loader import ConfigError, apply_overrides, load_struct, parse_override
from qbotd.config.robot import RobotConfig, load_robot_config
from qbotd.config.fleet import FleetConfig, load_fleet_config

__all__ = [
    "ConfigError",
    "FleetConfig",
    "RobotConfig",
    "apply_overrides",
    "load_fleet_config",
    "load_robot_config",
    "load_struct",
    "parse_override",
]
