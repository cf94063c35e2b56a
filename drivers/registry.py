"""Driver registry: drivers are found by name through the ``qbotd.drivers`` entry-point group.

Built-in drivers (``fake``, ``qbot2``) are registered in qbotd's own ``pyproject.toml``; a
third-party package adds one with::

    [project.entry-points."qbotd.drivers"]
    mybot = "mybot.driver:MyBotDriver"

The entry point names a factory ``(config: RobotConfig) -> Driver``.  Two distributions claiming
the same name is an error, never a silent pick.

A driver brings its own configuration: the top-level table named after it (``[mybot]``) is kept
as read and validated by the driver — ``config.driver_settings("mybot", MyBotSettings)``, a
``msgspec.Struct`` of its own, errors located like the file's (``robot.toml: mybot.port: …``) — in
its constructor and in ``check_config(config)``, which ``qbotd config check`` calls.  ``camera.kind``
is open: the driver says which kinds it serves.  ``qbotd.testing.conformance.check_driver`` runs a
driver through the contract the daemon relies on.
"""

from __future__ import annotations

from collections.abc import Callable
from importlib.metadata import EntryPoint, entry_points
from typing import TYPE_CHECKING, Any

from qbotd.core.errors import QbotdError

if TYPE_CHECKING:
    from qbotd.config.robot import RobotConfig
    from qbotd.drivers.contracts import Driver

GROUP = "qbotd.drivers"

DriverFactory = Callable[["RobotConfig"], "Driver"]


class DriverRegistryError(QbotdError):
    """A driver name is unknown, duplicated, or its entry point cannot be loaded."""

    exit_code = 2


def _entry_points() -> list[EntryPoint]:
    return list(entry_points(group=GROUP))


def available(eps: list[EntryPoint] | None = None) -> dict[str, EntryPoint]:
    """Map driver name → entry point; raises on a name registered twice."""
    found: dict[str, EntryPoint] = {}
    for ep in _entry_points() if eps is None else eps:
        if ep.name in found and found[ep.name].value != ep.value:
            raise DriverRegistryError(
                f"driver {ep.name!r} is registered twice: {found[ep.name].value} and {ep.value}"
            )
        found[ep.name] = ep
    return found


def load_factory(name: str, eps: list[EntryPoint] | None = None) -> DriverFactory:
    """Return the factory registered as ``name``."""
    drivers = available(eps)
    if name not in drivers:
        known = ", ".join(sorted(drivers)) or "none"
        raise DriverRegistryError(f"unknown driver {name!r} (installed: {known})")
    try:
        factory: Any = drivers[name].load()
    except ImportError as exc:
        raise DriverRegistryError(f"driver {name!r} cannot be loaded: {exc}") from None
    return factory  # type: ignore[no-any-return]


def create_driver(config: RobotConfig, eps: list[EntryPoint] | None = None) -> Driver:
    """Build the driver named by ``config.robot.driver``."""
    return load_factory(config.robot.driver, eps)(config)


def driver_settings(config: RobotConfig, eps: list[EntryPoint] | None = None) -> object | None:
    """The selected driver's own settings, validated (its ``check_config(config)``; raises
    ``ConfigError``), or ``None`` for a driver that brings none."""
    check = getattr(load_factory(config.robot.driver, eps), "check_config", None)
    return check(config) if callable(check) else None
