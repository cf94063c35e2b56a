"""The ``docking`` mode: ``qbotd dock`` (or the battery policy's ``auto_dock``) drives the robot
onto its docking station with kobuki_core's algorithm (:mod:`qbotd.behaviors.docking`).

:class:`DockFeed`, a built-in component, reads the dock IR receivers and the charger at the
feedback rate (50 Hz) while docking and hands them to the behavior (``ctx.extras``).  The mode
needs a base with :class:`~qbotd.drivers.contracts.DockSensors` (the feed refuses it otherwise); it ends in ``stopped`` —
``docked: charging`` or, after ``battery.dock_timeout_s``, ``timeout: the dock was not reached``.
The daemon's safety stop still wins: a bumper on the way is a ``stopped`` like in any mode.
"""

from __future__ import annotations

import asyncio
from typing import TYPE_CHECKING, Any

from qbotd.behaviors.docking import CHARGING, DOCK_IR, DockingBehavior
from qbotd.daemon.machine import ModeSpec
from qbotd.core.robot import DockIr
from qbotd.drivers.contracts import DockSensors

if TYPE_CHECKING:
    from qbotd.daemon.parts import DaemonInternals

DOCKING = "docking"
POLL_S = 0.02


def docking_mode() -> ModeSpec:
    return ModeSpec(
        DOCKING,
        lambda env: DockingBehavior(),
        aliases=("dock",),
        requires_camera=False,
        timeout_s=lambda c: c.battery.dock_timeout_s,
        timeout_mode="stopped",
        timeout_cause="timeout: the dock was not reached",
        remember_previous=False,
    )


class DockFeed:
    """Reads the dock IR and the charger while the robot docks (a built-in component)."""

    name = "dock"

    def __init__(self) -> None:
        self._daemon: DaemonInternals | None = None
        self._charger = "unknown"
        self.ir = DockIr()
        self.charging = False

    async def start(self, daemon: DaemonInternals) -> None:
        self._daemon = daemon
        daemon.context_sources[DOCK_IR] = lambda: self.ir
        daemon.context_sources[CHARGING] = lambda: self.charging
        daemon.status_sections["dock"] = self.status
        daemon.mode_guards.append(self.refusal)

    def refusal(self, mode: str) -> str | None:
        """Why ``docking`` cannot be entered (a ``mode_guards`` entry), or ``None``."""
        assert self._daemon is not None
        base = self._daemon.driver.base
        if mode == DOCKING and (not isinstance(base, DockSensors) or not getattr(base, "dock_available", True)):
            return "no docking station (the base has no dock IR sensors, or the world has no dock)"
        return None

    async def run(self) -> None:
        daemon = self._daemon
        assert daemon is not None
        base = daemon.driver.base
        if not isinstance(base, DockSensors):
            return
        while True:
            await asyncio.sleep(POLL_S)
            if daemon.mode != DOCKING:
                continue
            self.ir = await base.read_dock_ir()
            battery = await daemon.driver.base.read_battery()
            self.charging, self._charger = battery.charging, battery.charger

    async def stop(self) -> None:
        return None

    def status(self) -> dict[str, Any]:
        assert self._daemon is not None
        behavior = self._daemon.machine.behavior if self._daemon.machine is not None else None
        state = behavior.state if isinstance(behavior, DockingBehavior) else ""
        return {
            "state": state,
            "ir": {"right": self.ir.right, "central": self.ir.central, "left": self.ir.left},
            "charging": self.charging,
            "charger": self._charger,
        }
