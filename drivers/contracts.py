"""Capability interfaces every driver implements: a mobile base and an RGB-D camera.

One interface per capability, async methods, SI units in the names.  Behaviors read limits from
``Base.limits`` and never hard-code them.  ``close()`` is idempotent everywhere, and a base that is
closed has stopped its wheels.  Timestamps (``stamp_s``) are on the driver's clock: the event loop's
clock for real hardware, the world's simulated clock for the fake — see ``Driver.clock``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from qbotd.camera_model import CameraIntrinsics
from qbotd.geometry import Pose2D

RgbImage = npt.NDArray[np.uint8]
"""H×W×3 uint8, channels in RGB order."""
DepthImage = npt.NDArray[np.uint16]
"""H×W uint16 millimetres registered to the RGB image; 0 = no reading."""


@dataclass(frozen=True, slots=True)
class DriverLimits:
    """What a base can do.  Behaviors saturate against these, never against constants."""

    max_wheel_speed_mps: float = 0.7
    wheel_base_m: float = 0.235
    wheel_radius_m: float = 0.035
    robot_radius_m: float = 0.175
    max_angular_speed_radps: float = 3.14159
    max_linear_accel_mps2: float = 0.5
    max_angular_accel_radps2: float = 3.5
    command_timeout_s: float = 0.2
    """The base stops its wheels by itself when no fresh command arrives for this long."""


@dataclass(frozen=True, slots=True)
class Odometry:
    """Dead-reckoned pose and measured body velocity at ``stamp_s``."""

    stamp_s: float
    pose: Pose2D
    linear_mps: float = 0.0
    angular_radps: float = 0.0
    frame_id: str = "world"
    """The frame the pose is expressed in: "world" for the fake, "odom" (start pose applied) on hardware."""


@dataclass(frozen=True, slots=True)
class SafetyState:
    """Contact and drop sensors.  Any one of them set means: stop the wheels now."""

    stamp_s: float = 0.0
    bumper_left: bool = False
    bumper_center: bool = False
    bumper_right: bool = False
    cliff_left: bool = False
    cliff_center: bool = False
    cliff_right: bool = False
    wheel_drop_left: bool = False
    wheel_drop_right: bool = False

    @property
    def triggered(self) -> bool:
        """True when any bumper, cliff or wheel-drop sensor is active."""
        return any(self.active())

    def active(self) -> list[str]:
        """Names of the sensors that are active, e.g. ``["bumper_center"]``."""
        names = (
            "bumper_left",
            "bumper_center",
            "bumper_right",
            "cliff_left",
            "cliff_center",
            "cliff_right",
            "wheel_drop_left",
            "wheel_drop_right",
        )
        return [name for name in names if getattr(self, name)]


@dataclass(frozen=True, slots=True)
class BatteryState:
    """Battery voltage, charge estimate and charger state."""

    voltage_v: float
    percent: float
    charging: bool = False
    charger: str = "discharging"


@dataclass(frozen=True, slots=True)
class RgbdFrame:
    """One registered RGB-D frame."""

    rgb: RgbImage
    depth_mm: DepthImage
    stamp_s: float
    seq: int
    intrinsics: CameraIntrinsics = field(default_factory=CameraIntrinsics)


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


LED_COLORS = ("off", "green", "red", "orange")
"""What a Kobuki LED can show (orange = its red and green together)."""
SOUNDS = ("on", "off", "recharge", "button", "error", "cleaning_start", "cleaning_end")
"""The Kobuki's built-in sound sequences (command 4)."""


@dataclass(frozen=True, slots=True)
class DockIr:
    """The docking station's IR beacons as the base's three receivers see them (Kobuki packet 3).

    Each of ``right``, ``central``, ``left`` is a bit set of the dock's regions it receives:
    :data:`DOCK_NEAR_LEFT` … :data:`DOCK_FAR_RIGHT` (the station emits a near and a far field
    for its left, centre and right sectors).
    """

    stamp_s: float = 0.0
    right: int = 0
    central: int = 0
    left: int = 0


DOCK_NEAR_LEFT, DOCK_NEAR_CENTER, DOCK_NEAR_RIGHT = 0x01, 0x02, 0x04
DOCK_FAR_LEFT, DOCK_FAR_CENTER, DOCK_FAR_RIGHT = 0x10, 0x08, 0x20
"""Dock IR region bits (kobuki_core's ``DockDrive`` constants)."""


@runtime_checkable
class Signals(Protocol):
    """Optional base capability: show state on LEDs and play the base's sound sequences."""

    async def set_leds(self, led1: str, led2: str) -> None:
        """Set LED1 and LED2 to one of :data:`LED_COLORS` each."""

    async def play_sound(self, sequence: str) -> None:
        """Play one of :data:`SOUNDS`."""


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
