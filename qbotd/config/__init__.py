"""The daemon's configuration files (``config/*.toml``), assembled from each step's own settings.

TOML loading and located errors are the ground floor's (:mod:`qbotd.core.toml`).

``load_robot_config`` / ``load_fleet_config`` read a file once into frozen ``msgspec.Struct``s.
Any problem (missing file, TOML syntax, wrong type, out-of-range value, unknown key) raises
:class:`~qbotd.core.errors.ConfigError` whose message names the file, the key path and what was expected.
"""

from qbotd.config.fleet import FleetConfig, load_fleet_config
from qbotd.config.robot import RobotConfig, load_robot_config

__all__ = [
    "FleetConfig",
    "RobotConfig",
    "load_fleet_config",
    "load_robot_config",
]
