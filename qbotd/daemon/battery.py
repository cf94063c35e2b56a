"""Battery policy: finish safely when low, stop when critical, dock when asked to.

``[battery]`` in robot.toml sets the thresholds (percent as the base reports it).  At or below
``low_percent`` (and not charging) the robot finishes safely: it enters ``low_battery`` (wheels
stopped and held; the mode is published on the mesh, so its peers drop it from the ring or the
formation while their barriers still avoid it) — or, with ``auto_dock`` and a base with dock IR
sensors, ``docking``.  At or below ``critical_percent`` it is ``stopped`` whatever it was doing.
Until the battery recovers (``hysteresis_percent`` above low, or charging) only the modes that
cannot drain it further on their own are allowed.  Status ``power`` says which level and why.
"""

from __future__ import annotations

import asyncio
import math
from typing import TYPE_CHECKING, Any, Literal

from qbotd.behaviors.modes import StoppedBehavior
from qbotd.core.logsetup import get_logger
from qbotd.daemon.machine import ModeSpec

if TYPE_CHECKING:
    from qbotd.daemon.parts import DaemonInternals

Level = Literal["ok", "low", "critical"]
LOW_BATTERY = "low_battery"
LOW_MODES = frozenset({"stopped", "manual", LOW_BATTERY, "docking"})
"""What a robot with a low battery may do (manual lets a person carry it home)."""
CRITICAL_MODES = frozenset({"stopped", "manual"})
POLL_S = 0.25


def low_battery_mode() -> ModeSpec:
    """The hold a low battery ends in (entered by the policy only, never by the operator)."""
    return ModeSpec(LOW_BATTERY, lambda env: StoppedBehavior(), requires_camera=False, operator=False)


def classify(percent: float, charging: bool, previous: Level, low: float, critical: float, hysteresis: float) -> Level:
    """The battery level: charging is always ``ok``; ``low`` clears only above low + hysteresis."""
    if charging or not math.isfinite(percent):
        return "ok"
    if percent <= critical:
        return "critical"
    if percent <= low or (previous != "ok" and percent < low + hysteresis):
        return "low"
    return "ok"


class BatteryGuard:
    """The built-in component applying the policy (see the module docstring)."""

    name = "battery"

    def __init__(self) -> None:
        self._daemon: DaemonInternals | None = None
        self.level: Level = "ok"
        self.reason = ""
        self._log = get_logger("battery")

    async def start(self, daemon: DaemonInternals) -> None:
        self._daemon = daemon
        self._log = get_logger("battery", robot_id=daemon.robot_id)
        daemon.mode_guards.append(self.refusal)
        daemon.status_sections["power"] = self.status

    async def run(self) -> None:
        daemon = self._daemon
        assert daemon is not None
        while True:
            await asyncio.sleep(POLL_S)
            battery = daemon.battery
            if battery is None or not daemon.ready:
                continue
            b = daemon.config.battery
            level = classify(battery.percent, battery.charging, self.level, b.low_percent, b.critical_percent, b.hysteresis_percent)
            if level == self.level:
                continue
            previous, self.level = self.level, level
            if level == "ok":
                self.reason = ""
                self._log.info("battery recovered", percent=battery.percent, charging=battery.charging)
                continue
            threshold = b.critical_percent if level == "critical" else b.low_percent
            self.reason = f"battery {level}: {battery.percent:.0f}% <= {threshold:.0f}%"
            self._log.warning("battery " + level, percent=battery.percent, previous=previous)
            self._act(level)

    def _act(self, level: Level) -> None:
        daemon = self._daemon
        assert daemon is not None and daemon.machine is not None
        mode = daemon.mode
        if level == "critical":
            if mode not in CRITICAL_MODES:
                daemon.machine.request("stopped", f"{self.reason}: stopped")
            return
        if mode in LOW_MODES:
            return
        wants_dock = daemon.config.battery.auto_dock and "docking" in daemon.machine.specs
        if wants_dock and daemon.check_mode("docking") is None:
            daemon.machine.request("docking", f"{self.reason}: docking")
        else:
            daemon.machine.request(LOW_BATTERY, f"{self.reason}: finishing safely (stopped, left the formation)")

    def refusal(self, mode: str) -> str | None:
        """Why ``mode`` may not be entered at this battery level (a ``DaemonInternals.mode_guards`` entry)."""
        allowed = CRITICAL_MODES if self.level == "critical" else LOW_MODES if self.level == "low" else None
        if allowed is None or mode in allowed:
            return None
        return f"{self.reason} (allowed until it recovers: {', '.join(sorted(allowed))})"

    async def stop(self) -> None:
        return None

    def status(self) -> dict[str, Any]:
        return {"level": self.level, "reason": self.reason}
