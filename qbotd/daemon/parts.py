"""The daemon's built-in parts (live parameters, signals, the battery policy) and the view of the
daemon they get.

They run like components (``start``/``run``/``stop``, supervised in the TaskGroup) but are the
daemon's own, so they see more than an extension's :class:`~qbotd.daemon.extension.ComponentHost`:
the mode machine, the vision worker, the config they may replace (live parameters).  They get the
daemon through :class:`DaemonInternals`, so none of them imports :mod:`qbotd.daemon.app`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from qbotd.config.robot import RobotConfig
from qbotd.core.robot import BatteryState
from qbotd.daemon.control_socket import Handler
from qbotd.daemon.machine import ModeEnv, ModeMachine
from qbotd.daemon.vision_task import PerceptionPipeline, VisionWorker
from qbotd.drivers.contracts import Driver
from qbotd.telemetry.sink import TelemetrySink


class DaemonInternals(Protocol):
    """What a built-in part may use of the daemon (the :class:`~qbotd.daemon.app.Daemon` is one)."""

    config: RobotConfig
    """The config in force; live parameters replace it."""
    ready: bool
    status_sections: dict[str, Callable[[], Any]]
    socket_commands: dict[str, Handler]
    mode_guards: list[Callable[[str], str | None]]
    on_mode: list[Callable[[str, str, str], object]]

    @property
    def robot_id(self) -> str: ...
    @property
    def driver(self) -> Driver: ...
    @property
    def sink(self) -> TelemetrySink: ...
    @property
    def machine(self) -> ModeMachine | None: ...
    @property
    def vision(self) -> VisionWorker | None: ...
    @property
    def battery(self) -> BatteryState | None: ...
    @property
    def mode(self) -> str: ...

    def check_mode(self, mode: str) -> str | None: ...

    def mode_env_now(self) -> ModeEnv: ...

    def build_pipeline(self, config: RobotConfig) -> PerceptionPipeline: ...


class DaemonPart(Protocol):
    """A built-in part: supervised like a component, given :class:`DaemonInternals`."""

    name: str

    async def start(self, daemon: DaemonInternals) -> None: ...

    async def run(self) -> None: ...

    async def stop(self) -> None: ...
