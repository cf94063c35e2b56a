"""Capability interfaces every driver implements: a mobile base and an RGB-D camera.

The data they exchange (``DriverLimits``, ``Odometry``, ``SafetyState``, ``RgbdFrame``, …) is
shared vocabulary and lives in :mod:`qbotd.core.robot`.

One interface per capability, async methods, SI units in the names.  Behaviors read limits from
``Base.limits`` and never hard-code them.  ``close()`` is idempotent everywhere, and a base that is
closed has stopped its wheels.  Timestamps (``stamp_s``) are on the driver's clock: the event loop's
clock for real hardware, the world's simulated clock for the fake — see ``Driver.clock``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

from qbotd.core.camera import CameraIntrinsics
from qbotd.core.robot import BatteryState, DockIr, DriverLimits, Odometry, RgbdFrame, SafetyState

SafetyListener = Callable[[SafetyState], None]
"""Called from the driver (on the event loop) the moment a safety sensor changes."""


@runtime_checkable
class Base(Protocol):
    """A differential-drive mobile base."""

    @property
    def limits(self) -> DriverLimits: ...

    async def set_velocity(self, linear_mps: float, angular_radps: float) -> None:
        """Command body velocity.  The base applies its own saturation and acceleration limits."""

    async def set_wheel_speeds(self, left_mps: float, right_mps: float) -> None:
        """Command wheel rim speeds directly."""

    async def stop(self) -> None:
        """Command zero velocity at once (no ramp)."""

    async def read_odometry(self) -> Odometry: ...

    async def read_safety(self) -> SafetyState: ...

    async def read_battery(self) -> BatteryState: ...

    def add_safety_listener(self, listener: SafetyListener) -> None:
        """Register a callback run whenever the safety state changes."""

    def info(self) -> dict[str, object]:
        """Static facts for status: model, firmware version, link state, …"""


@runtime_checkable
class Signals(Protocol):
    """Optional base capability: show state on LEDs and play the base's sound sequences."""

    async def set_leds(self, led1: str, led2: str) -> None:
        """Set LED1 and LED2 to one of :data:`LED_COLORS` each."""

    async def play_sound(self, sequence: str) -> None:
        """Play one of :data:`~qbotd.core.robot.SOUNDS`."""


@runtime_checkable
class DockSensors(Protocol):
    """Optional base capability: the docking station's IR beacons."""

    async def read_dock_ir(self) -> DockIr: ...


@runtime_checkable
class Camera(Protocol):
    """A registered RGB-D camera."""

    @property
    def intrinsics(self) -> CameraIntrinsics: ...

    async def read_frame(self) -> RgbdFrame:
        """Wait for and return the next frame (never one already returned)."""


@runtime_checkable
class Driver(Protocol):
    """A robot: a base and, optionally, a camera.  ``start`` before use, ``close`` when done."""

    name: str

    @property
    def base(self) -> Base: ...

    @property
    def camera(self) -> Camera | None: ...

    def clock(self) -> float:
        """Now on the clock that stamps this driver's data (``stamp_s`` fields), seconds."""

    async def start(self) -> None: ...

    async def close(self) -> None:
        """Stop the wheels and release everything.  Idempotent."""
