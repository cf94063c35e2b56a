"""``QBot2Driver``: the registry's ``qbot2`` entry — a Kobuki base and (optionally) a Kinect.

Built from a :class:`~qbotd.config.robot.RobotConfig`:

- base: the driver's own ``[qbot2]`` table (:class:`QBot2Settings`: ``device`` — "" =
  ``/dev/kobuki``, else the first ``/dev/ttyUSB*`` — ``baud``, ``link_timeout_s``, ``guard``/
  ``guard_timeout_s`` (the base guard process)), ``limits.*`` (wheel base, speed/acceleration limits, command timeout);
- odometry in the shared ``world`` frame from ``start_pose``: the robot is assumed to be switched
  on (or the daemon started) exactly at the configured start pose in that frame (with ``--fleet``,
  its ``[[robots]] start_pose``), so dead-reckoned poses are world poses until wheel slip and gyro
  drift accumulate — hardware has no global localization, and this is what lets a fleet of QBot2s
  use each other's poses and sightings;
- camera: ``camera.kind`` "kinect" → :class:`~qbotd.drivers.qbot2.kinect.KinectCamera`
  (``device_index``, intrinsics, ``rate_hz``, ``frame_timeout_s``), "none" → no camera (the
  daemon stays in manual/stopped).  "fake" is refused: a real robot has no simulated camera.
"""

from __future__ import annotations

import asyncio
import math
from typing import TYPE_CHECKING, Annotated, Literal

import msgspec

from qbotd.core.errors import ConfigError
from qbotd.core.geometry import Pose2D
from qbotd.drivers.contracts import Base, Camera
from qbotd.drivers.qbot2.base import KobukiBase
from qbotd.drivers.qbot2.kinect import KinectCamera

if TYPE_CHECKING:
    from qbotd.config.robot import RobotConfig


class QBot2Settings(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """The QBot2 driver's own ``[qbot2]`` table: the Kobuki's serial link."""

    device: str = ""
    """"" = ``/dev/kobuki``, else the first ``/dev/ttyUSB*``."""
    baud: Literal[115200] = 115200
    link_timeout_s: Annotated[float, msgspec.Meta(ge=0.04, le=1.0)] = 0.1
    """No valid feedback packet for this long = link lost (the Kobuki streams one every 20 ms)."""
    guard: bool = True
    """Run the base guard process, which stops the base when the daemon stops beating."""
    guard_timeout_s: Annotated[float, msgspec.Meta(ge=0.05, le=0.5)] = 0.15
    """The guard stops the base after this long without a heartbeat (the daemon beats at 50 Hz)."""


CAMERA_KINDS = ("kinect", "none")
"""``camera.kind`` values the QBot2 serves: its Kinect, or no camera (base bring-up)."""


class QBot2Driver:
    """A QBot2: ``start()`` connects the base (and starts the Kinect), ``close()`` stops both."""

    name = "qbot2"

    @staticmethod
    def check_config(config: RobotConfig) -> QBot2Settings:
        """The driver's own ``[qbot2]`` table, validated, and ``camera.kind`` checked."""
        kind = config.camera.kind
        if kind not in CAMERA_KINDS:
            hint = " (a real robot has no simulated camera)" if kind == "fake" else ""
            raise ConfigError(
                f"camera.kind = {kind!r} cannot be used with the qbot2 driver{hint}: "
                "use 'kinect' or 'none' (e.g. --camera none for base bring-up)"
            )
        return config.driver_settings("qbot2", QBot2Settings)

    def __init__(self, config: RobotConfig) -> None:
        self.settings = settings = self.check_config(config)
        start = config.start_pose
        self._base = KobukiBase(
            settings.device,
            config.limits,
            start_pose=Pose2D(start.x_m, start.y_m, math.radians(start.theta_deg)),
            link_timeout_s=settings.link_timeout_s,
            guard_timeout_s=settings.guard_timeout_s if settings.guard else None,
        )
        cam = config.camera
        self._camera: KinectCamera | None = None
        if cam.kind == "kinect":
            try:
                self._camera = KinectCamera(
                    cam.intrinsics(),
                    device_index=cam.device_index,
                    rate_hz=cam.rate_hz,
                    frame_timeout_s=cam.frame_timeout_s,
                    first_frame_timeout_s=config.modes.startup_frame_timeout_s,
                )
            except ValueError as exc:
                raise ConfigError(f"camera: {exc}") from None
        self._started = False
        self._closed = False

    @property
    def base(self) -> Base:
        return self._base

    def clock(self) -> float:
        """The driver's time base: the event loop's clock (base and Kinect stamps are mapped onto it)."""
        return asyncio.get_running_loop().time()

    @property
    def kobuki(self) -> KobukiBase:
        """The concrete base (extras: raw command packets, link status)."""
        return self._base

    @property
    def camera(self) -> Camera | None:
        return self._camera

    @property
    def kinect(self) -> KinectCamera | None:
        return self._camera

    async def start(self) -> None:
        """Connect the base, then start the camera; on failure everything started is closed."""
        if self._started:
            return
        await self._base.start()
        if self._camera is not None:
            try:
                await self._camera.start()
            except BaseException:
                await self._base.close()
                raise
        self._started = True

    async def close(self) -> None:
        """Stop the wheels, end the camera thread, close the port.  Idempotent."""
        if self._closed:
            return
        self._closed = True
        await self._base.close()
        if self._camera is not None:
            await self._camera.close()

    def info(self) -> dict[str, object]:
        """Base and camera facts for status."""
        return {
            "driver": self.name,
            "base": self._base.info(),
            "camera": self._camera.info() if self._camera is not None else None,
        }
