"""The seed's turn-in-place law (eq. 3–4), with its argument normalised.

The seed sets v_R = −sin(e), v_L = sin(e) with e = centroid_x − screen_x in *pixels*; as a sine
argument that wraps every 6 px, so the robot would turn either way at random.  Here e is an angle:
either the camera bearing of the blob, e = atan(ξx/f) = −bearing (positive when the blob is right
of the image centre), or the pixel offset scaled to ±π/2 across the half-width,
e = (u − c_x)/(W/2)·π/2.  Both lie in (−π/2, π/2) where sin is monotonic, so the robot always turns
toward the blob.  A gain (m/s, ``ControlSettings.turn_gain``) scales the wheel speeds:
v_R = −g sin(e), v_L = g sin(e), i.e. v = 0, ω = −2 g sin(e)/b = 2 g sin(bearing)/b.
"""

from __future__ import annotations

import math

from qbotd.core.camera import CameraIntrinsics
from qbotd.core.commands import STOP, VelocityCommand
from qbotd.core.kinematics import LimitedCommand, limit_command, wheels_to_body
from qbotd.core.robot import DriverLimits


def pixel_offset_angle(u_px: float, intrinsics: CameraIntrinsics) -> float:
    """The seed's offset u − c_x scaled so the image edge is ±π/2 (positive right), rad."""
    return (u_px - intrinsics.cx_px) / (0.5 * intrinsics.width_px) * (0.5 * math.pi)


def turn_in_place_wheels(offset_rad: float, gain_mps: float) -> tuple[float, float]:
    """Seed eq. 3–4 with a normalised offset (positive = blob right of centre): (v_L, v_R), m/s."""
    if not (math.isfinite(offset_rad) and math.isfinite(gain_mps)):
        return 0.0, 0.0
    e = max(-0.5 * math.pi, min(0.5 * math.pi, offset_rad))
    return gain_mps * math.sin(e), -gain_mps * math.sin(e)


def turn_in_place(bearing_rad: float, gain_mps: float, limits: DriverLimits) -> LimitedCommand:
    """Turn toward a target at ``bearing_rad`` (REP-103, positive left) without moving forward.

    Uses e = −bearing (= atan(ξx/f)); the result is saturated to the base's limits.
    """
    left, right = turn_in_place_wheels(-bearing_rad, gain_mps)
    if not math.isfinite(bearing_rad):
        return limit_command(STOP, limits)
    return limit_command(VelocityCommand(*wheels_to_body(left, right, limits.wheel_base_m)), limits)
