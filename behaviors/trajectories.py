"""Reference trajectories for tracking (seed eq. 19–22) with analytic derivatives.

Circle:   x_d = c_x + R cos(γt),  y_d = c_y + R sin(γt)
Figure-8: x_d = c_x + R sin(2γt), y_d = c_y + R sin(γt)

From the flat outputs (x_d, y_d) and their first and second time derivatives:
θ_d = atan2(ẏ_d, ẋ_d), v_d = √(ẋ_d² + ẏ_d²), ω_d = (ẋ_d ÿ_d − ẏ_d ẍ_d)/v_d².
γ (rad/s) sets the speed: the circle runs at v_d = R|γ|, counter-clockwise for γ > 0.  Both curves
have v_d > 0 everywhere for γ ≠ 0, so θ_d and ω_d are always defined.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from qbotd.core.kinematics import body_to_wheels
from qbotd.core.robot import DriverLimits

SEED_START = (1.5, 1.5, math.pi / 2)
"""The seed's initial pose (eq. 27): x = 1.5 m, y = 1.5 m, θ = π/2."""


@dataclass(frozen=True, slots=True)
class ReferenceState:
    """The reference at one instant: position, derivatives and the unicycle inputs it implies."""

    t_s: float
    x_m: float
    y_m: float
    dx_mps: float
    dy_mps: float
    ddx_mps2: float
    ddy_mps2: float

    @property
    def speed_mps(self) -> float:
        """v_d = √(ẋ_d² + ẏ_d²)."""
        return math.hypot(self.dx_mps, self.dy_mps)

    @property
    def theta_rad(self) -> float:
        """θ_d = atan2(ẏ_d, ẋ_d)."""
        return math.atan2(self.dy_mps, self.dx_mps)

    @property
    def angular_radps(self) -> float:
        """ω_d = (ẋ_d ÿ_d − ẏ_d ẍ_d)/v_d² (0 where the reference stands still)."""
        v2 = self.dx_mps**2 + self.dy_mps**2
        if v2 < 1e-12:
            return 0.0
        return (self.dx_mps * self.ddy_mps2 - self.dy_mps * self.ddx_mps2) / v2


class Trajectory(Protocol):
    """A time-parametrised planar reference."""

    @property
    def name(self) -> str:
        """Short name for reports: ``circle``, ``figure8``."""

    def at(self, t_s: float) -> ReferenceState: ...

    @property
    def period_s(self) -> float:
        """Time of one full lap, s."""


@dataclass(frozen=True, slots=True)
class _PeriodicPath:
    """Centre, size R and rate γ shared by the seed's two references; checked on construction."""

    center: tuple[float, float] = (0.0, 0.0)
    radius_m: float = 1.0
    gamma_radps: float = 0.5

    def __post_init__(self) -> None:
        if not all(math.isfinite(c) for c in self.center):
            raise ValueError(f"center must be finite, got {self.center}")
        if not (math.isfinite(self.radius_m) and self.radius_m > 0.0):
            raise ValueError(f"radius must be > 0 m, got {self.radius_m}")
        if not (math.isfinite(self.gamma_radps) and self.gamma_radps != 0.0):
            raise ValueError(
                f"gamma must be a non-zero finite rate in rad/s (gamma = 0 gives v_d = 0), got {self.gamma_radps}"
            )

    @property
    def period_s(self) -> float:
        return 2.0 * math.pi / abs(self.gamma_radps)


@dataclass(frozen=True, slots=True)
class Circle(_PeriodicPath):
    """Seed eq. 19–20."""

    name: str = "circle"

    def at(self, t_s: float) -> ReferenceState:
        r, g = self.radius_m, self.gamma_radps
        c, s = math.cos(g * t_s), math.sin(g * t_s)
        return ReferenceState(
            t_s,
            self.center[0] + r * c,
            self.center[1] + r * s,
            -r * g * s,
            r * g * c,
            -r * g * g * c,
            -r * g * g * s,
        )


@dataclass(frozen=True, slots=True)
class FigureEight(_PeriodicPath):
    """Seed eq. 21–22 (default γ = 0.25 rad/s: peak speed √5·Rγ ≈ 0.56 m/s)."""

    gamma_radps: float = 0.25
    name: str = "figure8"

    def at(self, t_s: float) -> ReferenceState:
        r, g = self.radius_m, self.gamma_radps
        s2, c2 = math.sin(2.0 * g * t_s), math.cos(2.0 * g * t_s)
        s1, c1 = math.sin(g * t_s), math.cos(g * t_s)
        return ReferenceState(
            t_s,
            self.center[0] + r * s2,
            self.center[1] + r * s1,
            2.0 * r * g * c2,
            r * g * c1,
            -4.0 * r * g * g * s2,
            -r * g * g * s1,
        )


def make_trajectory(
    name: str, center: tuple[float, float], radius_m: float, gamma_radps: float | None = None
) -> Circle | FigureEight:
    """Build ``circle`` or ``figure8`` (default γ per shape when ``gamma_radps`` is None)."""
    if name == "circle":
        return Circle(center, radius_m, 0.5 if gamma_radps is None else gamma_radps)
    if name in ("figure8", "figure-8"):
        return FigureEight(center, radius_m, 0.25 if gamma_radps is None else gamma_radps)
    raise ValueError(f"trajectory must be 'circle' or 'figure8', got {name!r}")


@dataclass(frozen=True, slots=True)
class Feasibility:
    """Whether a base can follow a reference without saturating (sampled over one lap)."""

    feasible: bool
    peak_wheel_mps: float
    """Largest |v_L| or |v_R| the reference itself needs, m/s."""
    peak_speed_mps: float
    peak_angular_radps: float
    min_speed_mps: float
    reason: str = ""


def feasibility(trajectory: Trajectory, limits: DriverLimits, samples: int = 2000) -> Feasibility:
    """Compare the wheel speeds the reference needs with the base's limits."""
    times = np.linspace(0.0, trajectory.period_s, samples, endpoint=False)
    refs = [trajectory.at(float(t)) for t in times]
    speeds = [r.speed_mps for r in refs]
    omegas = [r.angular_radps for r in refs]
    wheels = [max(abs(w) for w in body_to_wheels(v, om, limits.wheel_base_m)) for v, om in zip(speeds, omegas)]
    peak_wheel, peak_omega = max(wheels), max(abs(w) for w in omegas)
    reasons = []
    if peak_wheel > limits.max_wheel_speed_mps:
        reasons.append(
            f"reference needs {peak_wheel:.3f} m/s at a wheel, the base allows {limits.max_wheel_speed_mps:.3f} m/s"
        )
    if peak_omega > limits.max_angular_speed_radps:
        reasons.append(
            f"reference turns at {peak_omega:.3f} rad/s, the base allows {limits.max_angular_speed_radps:.3f} rad/s"
        )
    return Feasibility(not reasons, peak_wheel, max(speeds), peak_omega, min(speeds), "; ".join(reasons))
