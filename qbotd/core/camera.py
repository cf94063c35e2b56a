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


def sphere_centre_pixel(
    intrinsics: CameraIntrinsics, u_px: float, v_px: float, radius_m: float, range_m: float
) -> tuple[float, float]:
    """Where a sphere's centre projects, given the centroid of its image (pixels).

    Off the optical axis a sphere images as an ellipse stretched along the radial line, and its
    centroid lies outside the centre's projection: at angle α off axis, with sin β = r/d, the
    ellipse centre is at tan-distance m = sin 2α / (cos 2α + cos 2β) from the principal point
    instead of tan α — for the 0.24 m ball at 1 m, 1.4 % further out, 5 mm sideways at the
    image border, which the shared estimate turned into a wrong turn rate.  Solved for α:
    2α = atan m + asin(m·cos 2β / √(1 + m²)).  Square pixels assumed (Kinect: fx = fy).
    """
    xn = (u_px - intrinsics.cx_px) / intrinsics.fx_px
    yn = (v_px - intrinsics.cy_px) / intrinsics.fy_px
    m = math.hypot(xn, yn)
    if m == 0.0 or not range_m > radius_m > 0.0:
        return u_px, v_px
    sin_b = radius_m / range_m
    cos_2b = 1.0 - 2.0 * sin_b * sin_b
    two_alpha = math.atan(m) + math.asin(min(1.0, m * cos_2b / math.sqrt(1.0 + m * m)))
    scale = math.tan(0.5 * two_alpha) / m
    return intrinsics.cx_px + intrinsics.fx_px * xn * scale, intrinsics.cy_px + intrinsics.fy_px * yn * scale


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
