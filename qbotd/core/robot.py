"""Robot data types every layer shares: limits, odometry, safety, battery, RGB-D frames, robot ids.

Plain immutable values with SI units in the names.  Timestamps (``stamp_s``) are on the driver's
clock: the event loop's clock for real hardware, the world's simulated clock for the fake.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Annotated

import msgspec
import numpy as np
import numpy.typing as npt

from qbotd.core.camera import CameraIntrinsics
from qbotd.core.geometry import Pose2D

ROBOT_ID_PATTERN = r"^[a-z][a-z0-9_-]{0,31}$"
"""A robot id (config, mesh messages, key files): a lower-case letter, then up to 31 of ``a-z0-9_-``."""
RobotId = Annotated[str, msgspec.Meta(pattern=ROBOT_ID_PATTERN)]

RgbImage = npt.NDArray[np.uint8]
"""H×W×3 uint8, channels in RGB order."""
DepthImage = npt.NDArray[np.uint16]
"""H×W uint16 millimetres registered to the RGB image; 0 = no reading."""


class DriverLimits(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """What a base can do (the ``[limits]`` table of ``robot.toml``).  Behaviors saturate against
    these, never against constants.  Decoding (config, ``--set``) validates every range; code that
    builds one directly (the simulator's ideal base) is trusted."""

    max_wheel_speed_mps: Annotated[float, msgspec.Meta(gt=0.0, le=0.7)] = 0.7
    """The Kobuki's rated 0.7 m/s rim speed."""
    wheel_base_m: Annotated[float, msgspec.Meta(gt=0.1, lt=0.5)] = 0.235
    wheel_radius_m: Annotated[float, msgspec.Meta(gt=0.0, lt=0.2)] = 0.035
    robot_radius_m: Annotated[float, msgspec.Meta(gt=0.0, lt=1.0)] = 0.175
    max_angular_speed_radps: Annotated[float, msgspec.Meta(gt=0.0, le=math.pi)] = math.pi
    max_linear_accel_mps2: Annotated[float, msgspec.Meta(gt=0.0, le=5.0)] = 0.5
    max_angular_accel_radps2: Annotated[float, msgspec.Meta(gt=0.0, le=20.0)] = 3.5
    command_timeout_s: Annotated[float, msgspec.Meta(gt=0.0, le=2.0)] = 0.2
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
