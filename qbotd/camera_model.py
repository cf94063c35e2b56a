"""The pinhole camera model shared by perception (back-projection) and the fake world (rendering).

Image coordinates: u to the right, v down, origin at the top-left pixel's centre.  The camera's
optical frame is z forward, x right, y down; the robot frame is REP-103 (x forward, y left, z up).
The camera sits ``height_m`` above the floor on the robot's centre line, ``forward_m`` ahead of the
wheel axle, pitched down by ``tilt_rad`` (positive tilt looks at the floor).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels for a ``width_px`` × ``height_px`` image (no distortion)."""

    width_px: int = 640
    height_px: int = 480
    fx_px: float = 525.0
    fy_px: float = 525.0
    cx_px: float = 319.5
    cy_px: float = 239.5

    def bearing_rad(self, u_px: float) -> float:
        """Horizontal bearing of image column ``u_px`` in the robot frame.

        Sign convention (REP-103): positive to the robot's left, i.e. ``−atan(ξx/f)`` with
        ξx = u − cx the image-plane offset to the right.  A target right of centre has a negative
        bearing and the pursuit law ``ω = K_ω·bearing`` (= −K_ω atan(ξx/f)) turns clockwise.
        """
        return -math.atan((u_px - self.cx_px) / self.fx_px)


@dataclass(frozen=True, slots=True)
class CameraMount:
    """Where the camera sits on the robot (metres, radians; tilt > 0 pitches down)."""

    height_m: float = 0.30
    forward_m: float = 0.10
    tilt_rad: float = 0.0


def optical_to_robot(
    mount: CameraMount, x_opt: float, y_opt: float, z_opt: float
) -> tuple[float, float, float]:
    """Map a point from the camera's optical frame (x right, y down, z forward) to the robot frame.

    The robot frame's origin is on the floor below the wheel axle's centre, z up.
    """
    c, s = math.cos(mount.tilt_rad), math.sin(mount.tilt_rad)
    # Untilted camera: forward = z_opt, left = −x_opt, up = −y_opt.  Pitch down by tilt about y.
    forward = c * z_opt - s * y_opt
    up = -s * z_opt - c * y_opt
    return mount.forward_m + forward, -x_opt, mount.height_m + up


def robot_to_optical(
    mount: CameraMount, x_m: float, y_m: float, z_m: float
) -> tuple[float, float, float]:
    """Inverse of :func:`optical_to_robot`."""
    c, s = math.cos(mount.tilt_rad), math.sin(mount.tilt_rad)
    forward = x_m - mount.forward_m
    up = z_m - mount.height_m
    z_opt = c * forward - s * up
    y_opt = -s * forward - c * up
    return -y_m, y_opt, z_opt
