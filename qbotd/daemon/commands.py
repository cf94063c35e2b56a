"""The daemon's own control-socket commands: ``ping``, ``status``, ``mode`` and ``drive``.

Each is a :data:`~qbotd.daemon.control_socket.Handler` (request object in, reply object out,
:class:`~qbotd.daemon.control_socket.RequestError` to refuse); components add theirs through
:meth:`~qbotd.daemon.extension.ComponentHost.add_command`.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from qbotd.behaviors.modes import ManualCommand
from qbotd.core.commands import VelocityCommand
from qbotd.core.kinematics import limit_command
from qbotd.core.robot import DriverLimits
from qbotd.daemon.control_socket import Handler, RequestError
from qbotd.daemon.machine import ModeSpec

LINK_DOWN = frozenset({"connecting", "lost", "closed"})
"""``Base.info()["link"]`` values in which the base obeys nothing but stops."""


def finite_float(value: object) -> float | None:
    """``value`` as a finite float, or ``None`` (booleans, strings, NaN, ±inf, ints beyond float)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


def operator_commands(
    *,
    robot_id: str,
    status: Callable[[], Mapping[str, Any]],
    mode: Callable[[], str],
    request_mode: Callable[[str, str], str],
    specs: Sequence[ModeSpec],
    link_state: Callable[[], object],
    limits: DriverLimits,
    manual_expiry_s: Callable[[], float],
    set_manual: Callable[[ManualCommand], None],
) -> dict[str, Handler]:
    """The handlers, by command name."""

    def mode_command(req: Mapping[str, Any]) -> Mapping[str, Any]:
        name = req.get("mode")
        if not isinstance(name, str):
            raise RequestError("mode: expected a string field 'mode'")
        spec = next((s for s in specs if name in (s.name, *s.aliases)), None)
        if spec is not None and not spec.operator:
            raise RequestError(f"cannot enter {spec.name}: entered by the daemon itself, not on request")
        entered = request_mode(name, "operator")
        return {"mode": entered, "previous": mode()}

    def drive_command(req: Mapping[str, Any]) -> Mapping[str, Any]:
        values = []
        for key in ("linear_mps", "angular_radps"):
            value = req.get(key, 0.0)
            number = finite_float(value)
            if number is None:
                shown = repr(value) if len(repr(value)) <= 40 else f"{repr(value)[:40]}…"
                raise RequestError(f"drive: {key} must be a finite number, got {shown}")
            values.append(number)
        if mode() != "manual":
            raise RequestError(f"drive: not in manual mode (mode is {mode()}; run `qbotd mode manual` first)")
        link = link_state()
        if link in LINK_DOWN:
            raise RequestError(f"drive: the base link is {link}: the wheels are held stopped until it is up")
        asked = VelocityCommand(values[0], values[1])
        limited = limit_command(asked, limits)
        set_manual(ManualCommand(limited.command, asyncio.get_running_loop().time()))
        return {
            "linear_mps": limited.command.linear_mps,
            "angular_radps": limited.command.angular_radps,
            "limited": limited.saturated,
            "expires_s": manual_expiry_s(),
        }

    return {
        "ping": lambda req: {"pong": True, "robot_id": robot_id},
        "status": lambda req: status(),
        "mode": mode_command,
        "drive": drive_command,
    }
