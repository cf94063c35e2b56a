"""Differential-drive conversions and wheel saturation: the one place (v, ω) meets (v_L, v_R).

v_R = v + ω b/2, v_L = v − ω b/2 with b the wheel base (``DriverLimits.wheel_base_m``).  Saturation
scales both wheels by one factor so the path curvature ω/v is kept; limits always come from
``DriverLimits``, never from constants.  Non-finite input stops the wheels: no NaN or inf can reach a
wheel command through these functions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from qbotd.core.commands import STOP, VelocityCommand
from qbotd.core.geometry import Pose2D, wrap_angle
from qbotd.core.robot import DriverLimits


def wheels_to_body(left_mps: float, right_mps: float, wheel_base_m: float) -> tuple[float, float]:
    """(v_L, v_R) → (v, ω):  v = (v_R + v_L)/2, ω = (v_R − v_L)/b."""
    return 0.5 * (right_mps + left_mps), (right_mps - left_mps) / wheel_base_m


def body_to_wheels(linear_mps: float, angular_radps: float, wheel_base_m: float) -> tuple[float, float]:
    """(v, ω) → (v_L, v_R):  v_R = v + ω b/2, v_L = v − ω b/2."""
    half = 0.5 * angular_radps * wheel_base_m
    return linear_mps - half, linear_mps + half


def saturate_wheels(left_mps: float, right_mps: float, max_mps: float) -> tuple[float, float, bool]:
    """Scale both wheel speeds by one factor so neither exceeds ``max_mps`` (curvature kept).

    Returns the scaled speeds and whether scaling was needed.  Non-finite input stops the wheels
    (and counts as saturated).
    """
    if not (math.isfinite(left_mps) and math.isfinite(right_mps)):
        return 0.0, 0.0, True
    peak = max(abs(left_mps), abs(right_mps))
    if peak <= max_mps:
        return left_mps, right_mps, False
    scale = max_mps / peak
    # The clip only removes the last-ulp overshoot of the product, so the limit holds exactly.
    return (
        max(-max_mps, min(max_mps, left_mps * scale)),
        max(-max_mps, min(max_mps, right_mps * scale)),
        True,
    )


def base_wheel_speeds(linear_mps: float, angular_radps: float, limits: DriverLimits) -> tuple[float, float, bool]:
    """What the base itself does with a (v, ω) request: (v_L, v_R, saturated), m/s.

    ω is clipped to ``max_angular_speed_radps`` on its own (v kept, unlike :func:`limit_command`,
    which the daemon applies first and which keeps the curvature), then both wheels are scaled to
    ``max_wheel_speed_mps``.  The QBot2 driver and the fake world's base share it, so the real and
    the simulated base saturate alike.  Non-finite input stops the wheels.
    """
    if not (math.isfinite(linear_mps) and math.isfinite(angular_radps)):
        return 0.0, 0.0, True
    cap = limits.max_angular_speed_radps
    clipped = max(-cap, min(cap, angular_radps))
    left, right, scaled = saturate_wheels(*body_to_wheels(linear_mps, clipped, limits.wheel_base_m), limits.max_wheel_speed_mps)
    return left, right, scaled or clipped != angular_radps


@dataclass(frozen=True, slots=True)
class LimitedCommand:
    """A body command after the base's limits: what the wheels will be asked to do."""

    command: VelocityCommand
    left_mps: float
    right_mps: float
    saturated: bool
    """True when the request was scaled, clipped, or replaced by STOP because it was not finite."""


def limit_command(command: VelocityCommand, limits: DriverLimits) -> LimitedCommand:
    """Apply the base's limits to a body command, keeping its curvature.

    ω is first clipped to ``max_angular_speed_radps`` (v scaled by the same factor, so the curvature
    is still kept), then both wheels are scaled to ``max_wheel_speed_mps``.  A non-finite request
    becomes STOP.
    """
    v, w = command.linear_mps, command.angular_radps
    if not (math.isfinite(v) and math.isfinite(w)):
        return LimitedCommand(STOP, 0.0, 0.0, True)
    clipped = False
    cap = limits.max_angular_speed_radps
    if abs(w) > cap:
        scale = cap / abs(w)
        v, w, clipped = v * scale, w * scale, True
    left, right, scaled = saturate_wheels(*body_to_wheels(v, w, limits.wheel_base_m), limits.max_wheel_speed_mps)
    v, w = wheels_to_body(left, right, limits.wheel_base_m)
    return LimitedCommand(VelocityCommand(v, w), left, right, clipped or scaled)


def max_linear_for_turn(angular_radps: float, limits: DriverLimits) -> float:
    """The largest forward speed the wheels allow while turning at ``angular_radps``, m/s."""
    return max(0.0, limits.max_wheel_speed_mps - 0.5 * abs(angular_radps) * limits.wheel_base_m)


def integrate_arc(pose: Pose2D, linear_mps: float, angular_radps: float, dt_s: float) -> Pose2D:
    """Exact unicycle motion for constant (v, ω) over ``dt_s`` (the arc a held command drives)."""
    theta = pose.theta_rad
    dtheta = angular_radps * dt_s
    if abs(dtheta) < 1e-9:
        # Second-order series of the arc formula: exact to rounding for tiny turns.
        dx = linear_mps * dt_s * (math.cos(theta) - 0.5 * dtheta * math.sin(theta))
        dy = linear_mps * dt_s * (math.sin(theta) + 0.5 * dtheta * math.cos(theta))
    else:
        radius = linear_mps / angular_radps
        dx = radius * (math.sin(theta + dtheta) - math.sin(theta))
        dy = -radius * (math.cos(theta + dtheta) - math.cos(theta))
    return Pose2D(pose.x_m + dx, pose.y_m + dy, wrap_angle(theta + dtheta))
