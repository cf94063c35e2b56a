"""A toy qbotd driver: a differential base that integrates its commands exactly, no camera.

It brings its own configuration, the ``[toy]`` table of robot.toml, validated by its own struct.
"""

from __future__ import annotations

import asyncio
from typing import Annotated, Any

import msgspec

from qbotd.config.robot import RobotConfig
from qbotd.core.commands import VelocityCommand
from qbotd.core.errors import ConfigError
from qbotd.core.geometry import Pose2D
from qbotd.core.kinematics import integrate_arc, limit_command
from qbotd.core.robot import BatteryState, DriverLimits, Odometry, SafetyState
from qbotd.drivers.contracts import Base, Camera, SafetyListener


class ToySettings(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """The ``[toy]`` table."""

    label: str = "toy"
    speed_scale: Annotated[float, msgspec.Meta(gt=0.0, le=1.0)] = 1.0
    """The wheels reach this fraction of the commanded speed (a worn gearbox)."""
    battery_percent: Annotated[float, msgspec.Meta(ge=0.0, le=100.0)] = 90.0


class ToyBase:
    def __init__(self, limits: DriverLimits, settings: ToySettings) -> None:
        self._limits = limits
        self._settings = settings
        self._command = VelocityCommand()
        self._pose = Pose2D()
        self._since = 0.0
        self._listeners: list[SafetyListener] = []
        self._closed = False

    @property
    def limits(self) -> DriverLimits:
        return self._limits

    def _advance(self) -> float:
        now = asyncio.get_running_loop().time()
        dt, self._since = now - self._since, now
        scale = self._settings.speed_scale
        self._pose = integrate_arc(self._pose, self._command.linear_mps * scale, self._command.angular_radps * scale, dt)
        return now

    async def set_velocity(self, linear_mps: float, angular_radps: float) -> None:
        self._advance()
        asked = VelocityCommand(linear_mps, angular_radps)
        if not asked.is_finite():
            self._command = VelocityCommand()
            raise ValueError(f"non-finite command ({linear_mps}, {angular_radps}); wheels stopped")
        self._command = VelocityCommand() if self._closed else limit_command(asked, self._limits).command

    async def set_wheel_speeds(self, left_mps: float, right_mps: float) -> None:
        b = self._limits.wheel_base_m
        await self.set_velocity((left_mps + right_mps) / 2, (right_mps - left_mps) / b)

    async def stop(self) -> None:
        self._advance()
        self._command = VelocityCommand()

    async def read_odometry(self) -> Odometry:
        now = self._advance()
        scale = self._settings.speed_scale
        return Odometry(now, self._pose, self._command.linear_mps * scale, self._command.angular_radps * scale)

    async def read_safety(self) -> SafetyState:
        return SafetyState(stamp_s=asyncio.get_running_loop().time())

    async def read_battery(self) -> BatteryState:
        return BatteryState(12.0, self._settings.battery_percent)

    def add_safety_listener(self, listener: SafetyListener) -> None:
        self._listeners.append(listener)

    def info(self) -> dict[str, object]:
        return {"model": "toy base", "label": self._settings.label, "speed_scale": self._settings.speed_scale,
                "closed": self._closed}

    def close(self) -> None:
        self._command = VelocityCommand()
        self._closed = True


class ToyDriver:
    name = "toy"

    @staticmethod
    def check_config(config: RobotConfig) -> ToySettings:
        if config.camera.kind != "none":
            raise ConfigError(f"camera.kind: the toy driver has no camera, set it to 'none' (got {config.camera.kind!r})")
        return config.driver_settings("toy", ToySettings)

    def __init__(self, config: RobotConfig) -> None:
        self.settings = self.check_config(config)
        self._base = ToyBase(config.limits, self.settings)

    @property
    def base(self) -> Base:
        return self._base

    @property
    def camera(self) -> Camera | None:
        return None

    def clock(self) -> float:
        return asyncio.get_running_loop().time()

    async def start(self) -> None:
        self._base._since = asyncio.get_running_loop().time()

    async def close(self) -> None:
        self._base.close()


__all__ = ["ToyDriver", "ToySettings"]
