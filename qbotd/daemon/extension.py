"""The daemon extension contract: what a component implements and the small interface it receives.

A component (the fleet's mesh is one, :mod:`qbotd.fleet.component`) plugs into one robot's daemon
without reaching into it::

    class Component(Protocol):
        name: str
        async def start(self, host: ComponentHost) -> None   # register hooks, bind sockets
        async def run(self) -> None                          # a task of the daemon's TaskGroup
        async def stop(self) -> None                         # at shutdown, wheels already zero

In ``start`` the component registers what it adds through the :class:`ComponentHost` it is given:
status sections and control-socket commands, behavior-context and estimate sources, tick/mode/
ready hooks; later it may ask for a mode (``request_mode``, checked like an operator's request)
and read the daemon's state as a :class:`DaemonSnapshot` (a frozen copy: a component cannot
change the daemon, only ask it).  ``run`` raising is a daemon crash (wheels zero, exit 1);
``stop`` must be idempotent and quick.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from qbotd.core.observation import Perception
from qbotd.core.robot import Odometry, SafetyState
from qbotd.core.views import EstimateView
from qbotd.daemon.control_socket import Handler


@dataclass(frozen=True, slots=True)
class DaemonSnapshot:
    """The daemon's state at one instant, read-only."""

    robot_id: str
    mode: str
    ready: bool
    """Startup has passed (the first mode after it was entered)."""
    odometry: Odometry | None
    """The newest odometry (read every control tick)."""
    perception: Perception | None
    """The newest perception the control loop took, stamps on the driver's clock; the same object
    until a new one arrives (``is`` tells a new one from the last)."""
    safety: SafetyState


class ComponentHost(Protocol):
    """What a component receives in ``start``: the daemon's extension points, nothing more."""

    @property
    def robot_id(self) -> str: ...

    @property
    def driver_clock(self) -> Callable[[], float] | None:
        """The clock that stamps the driver's data when the driver has its own (the fake world's
        time), else ``None`` (hardware stamps on the event loop's clock)."""

    def add_status_section(self, key: str, provider: Callable[[], Any]) -> None:
        """``status`` replies get ``key: provider()`` (JSON-able; replaces a default section)."""

    def add_command(self, name: str, handler: Handler) -> None:
        """A new control-socket command ``{"cmd": name, …}``: the request object in, the reply
        object out (raise :class:`~qbotd.daemon.control_socket.RequestError` to refuse)."""

    def add_context_source(self, key: str, source: Callable[[], object]) -> None:
        """Behaviors see ``ctx.extras[key] = source()`` every tick."""

    def set_estimate_source(self, source: Callable[[], EstimateView | None]) -> None:
        """The fused target estimate behaviors see as ``ctx.estimate`` (stamps on the loop clock)."""

    def on_tick(self, callback: Callable[[float], object]) -> None:
        """Called after every control tick with the loop time the wheel command was sent."""

    def on_mode(self, callback: Callable[[str, str, str], object]) -> None:
        """Called with (mode, previous, cause) on every mode change."""

    def on_ready(self, callback: Callable[[str], object]) -> None:
        """Called once with the first mode after startup passed."""

    def check_mode(self, mode: str) -> str | None:
        """Why ``mode`` may not be entered now, or ``None``."""

    def request_mode(self, mode: str, cause: str) -> str:
        """Ask for ``mode`` (resolved name returned); raises ``RequestError`` with the reason."""

    def snapshot(self) -> DaemonSnapshot: ...


class Component(Protocol):
    """An extension the daemon supervises (see the module docstring)."""

    name: str

    async def start(self, host: ComponentHost) -> None: ...

    async def run(self) -> None: ...

    async def stop(self) -> None: ...
