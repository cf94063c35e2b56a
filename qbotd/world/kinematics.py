"""Differential-drive kinematics with QBot2 limits: the physics the fake robot obeys.

The wheels follow their commanded rim speeds subject to body acceleration limits and per-wheel
saturation that keeps the path curvature (both wheels scaled by one factor).  Over one step the
wheel speeds are held constant, so the pose is integrated exactly along the arc: for constant
commands the result matches the closed-form unicycle solution to rounding error, whatever the
step.  Optional actuator noise and wheel slip are drawn from a seeded generator.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from qbotd.core.geometry import Pose2D
from qbotd.core.kinematics import (
    base_wheel_speeds,
    body_to_wheels,
    integrate_arc,
    saturate_wheels,
    wheels_to_body,
)
from qbotd.core.robot import DriverLimits


@dataclass(frozen=True, slots=True)
class ActuatorNoise:
    """Seeded imperfections of the real base.  All zero = ideal kinematics."""

    speed_noise_std: float = 0.0
    """Multiplicative Gaussian noise on each wheel's achieved speed (fraction, e.g. 0.02)."""
    slip_fraction: float = 0.0
    """Mean fraction of wheel motion lost to slip (0.01 = 1 %)."""


@dataclass(frozen=True, slots=True)
class WheelState:
    """Achieved wheel rim speeds, m/s."""

    left_mps: float = 0.0
    right_mps: float = 0.0


class DiffDrive:
    """One differential-drive robot body: commanded wheel speeds in, true pose out."""

    def __init__(
        self,
        limits: DriverLimits,
        pose: Pose2D = Pose2D(),
        noise: ActuatorNoise = ActuatorNoise(),
        seed: int = 0,
    ) -> None:
        self.limits = limits
        self.pose = pose
        self.noise = noise
        self.wheels = WheelState()
        self.command = WheelState()
        self.saturated = False
        self._rng = np.random.default_rng(seed)
        self._z: list[float] = []

    def command_wheels(self, left_mps: float, right_mps: float) -> None:
        """Set the wheel speed targets (saturated here, keeping curvature)."""
        left, right, self.saturated = saturate_wheels(
            left_mps, right_mps, self.limits.max_wheel_speed_mps
        )
        self.command = WheelState(left, right)

    def command_body(self, linear_mps: float, angular_radps: float) -> None:
        """Set a (v, ω) target as the real base takes it (:func:`base_wheel_speeds`: ω limited on
        its own, then the wheels; non-finite → stop)."""
        left, right, self.saturated = base_wheel_speeds(linear_mps, angular_radps, self.limits)
        self.command = WheelState(left, right)

    def _ramp(self, dt_s: float) -> WheelState:
        """Move the achieved wheel speeds toward the command within the acceleration limits."""
        b = self.limits.wheel_base_m
        v0, w0 = wheels_to_body(self.wheels.left_mps, self.wheels.right_mps, b)
        v1, w1 = wheels_to_body(self.command.left_mps, self.command.right_mps, b)
        dv_max = self.limits.max_linear_accel_mps2 * dt_s
        dw_max = self.limits.max_angular_accel_radps2 * dt_s
        v = v0 + max(-dv_max, min(dv_max, v1 - v0))
        w = w0 + max(-dw_max, min(dw_max, w1 - w0))
        left, right = body_to_wheels(v, w, b)
        left, right, _ = saturate_wheels(left, right, self.limits.max_wheel_speed_mps)
        return WheelState(left, right)

    def step(self, dt_s: float) -> Pose2D:
        """Advance ``dt_s`` seconds; returns the new true pose."""
        if dt_s <= 0.0:
            return self.pose
        self.wheels = self._ramp(dt_s)
        left, right = self.wheels.left_mps, self.wheels.right_mps
        if self.noise.speed_noise_std > 0.0 or self.noise.slip_fraction > 0.0:
            if not self._z:
                # The stream as normal(0, σ, 2) then normal(f, f/2, 2) per step drew it:
                # Generator.normal is loc + scale·z over the same standard normals.
                self._z = self._rng.standard_normal(512).tolist()[::-1]
            z = self._z
            sd, sf = self.noise.speed_noise_std, self.noise.slip_fraction
            g0, g1 = 1.0 + (0.0 + sd * z.pop()), 1.0 + (0.0 + sd * z.pop())
            s0, s1 = 1.0 - abs(sf + sf / 2 * z.pop()), 1.0 - abs(sf + sf / 2 * z.pop())
            left *= g0 * s0
            right *= g1 * s1
        v, w = wheels_to_body(left, right, self.limits.wheel_base_m)
        self.pose = integrate_arc(self.pose, v, w, dt_s)
        return self.pose

    def velocity(self) -> tuple[float, float]:
        """Achieved (v, ω)."""
        return wheels_to_body(self.wheels.left_mps, self.wheels.right_mps, self.limits.wheel_base_m)

    def teleport(self, pose: Pose2D) -> None:
        """Place the robot (scenario set-up, tests); wheels stop."""
        self.pose = replace(pose)
        self.wheels = WheelState()
        self.command = WheelState()
