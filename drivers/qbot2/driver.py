"""``QBot2Driver``: the registry's ``qbot2`` entry — a Kobuki base and (optionally) a Kinect.

Built from a :class:`~qbotd.config.robot.RobotConfig`:

- base: ``serial.device`` ("" = ``/dev/kobuki``, else the first ``/dev/ttyUSB*``),
  ``serial.link_timeout_s``, ``serial.guard``/``guard_timeout_s`` (the base guard process), ``limits.*`` (wheel base, speed/acceleration limits, command timeout);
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
from typing import TYPE_CHECKING

from qbotd.config.loader import ConfigError
from qbotd.drivers.contracts import Base, Camera
from qbotd.drivers.qbot2.base import KobukiBase
from qbotd.drivers.qbot2.kinect import KinectCamera
from qbotd.geometry import Pose2D

if TYPE_CHECKING:
    from qbotd.config.robot import RobotConfig


class QBot2Driver:
    """A QBot2: ``start()`` connects the base (and starts the Kinect), ``close()`` stops both."""

    name = "qbot2"

    def __init__(self, config: RobotConfig) -> None:
        start = config.start_pose
        self._base = KobukiBase(
            config.serial.device,
            config.limits.to_limits(),
            start_pose=Pose2D(start.x_m, start.y_m, math.radians(start.theta_deg)),
            link_timeout_s=config.serial.link_timeout_s,
            guard_timeout_s=config.serial.guard_timeout_s if config.serial.guard else None,
        )
        cam = config.camera
        if cam.kind == "fake":
            raise ConfigError(
                "camera.kind = 'fake' cannot be used with the qbot2 driver: "
                "use 'kinect' or 'none' (e.g. --camera none for base bring-up)"
            )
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
