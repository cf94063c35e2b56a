"""Trajectory-tracking laws for the unicycle (seed §5.2, eq. 8–18 and 23–26).

Three controllers share one interface (:class:`TrackingController`):

* ``dfl`` — dynamic feedback linearization (eq. 8–14).  Compensator state ξ = v; with PD terms
  u = p̈_d + k_p (p_d − p) + k_d (ṗ_d − ṗ) and ṗ = ξ (cos θ, sin θ):
  ξ̇ = u1 cos θ + u2 sin θ,  ω = (u2 cos θ − u1 sin θ)/ξ,  v = ξ.
  The law is singular at ξ = 0: ξ starts at v_d(0) and is kept at |ξ| ≥ ``xi_min_mps``; it is also
  kept within ±``xi_max_mps`` (the wheel limit) so it cannot wind up while the wheels saturate.
* ``linear`` — approximate linearization (eq. 23–25) with the seed's gains (eq. 17–18):
  v = v_d cos e3 + k1 e1,  ω = ω_d + k2 e2 + k3 e3,  k1 = k3 = 2ζa,  k2 = (a² − ω_d²)/v_d.
  Closed-loop polynomial of the linearized error (λ + 2ζa)(λ² + 2ζaλ + a²): every mode decays at
  least as fast as exp(−ζat).  Only valid near the reference, and needs v_d ≠ 0.
* ``nonlinear`` — the nonlinear version (eq. 15–16, 26):
  v = v_d cos e3 + k1 e1,  ω = ω_d + k2 v_d (sin e3 / e3) e2 + k3 e3,
  k1 = k3 = 2ζ√(ω_d² + b v_d²),  k2 = b.  Globally convergent for a persistently moving reference.

Errors are in the robot frame: e1 = cos θ Δx + sin θ Δy, e2 = −sin θ Δx + cos θ Δy,
e3 = wrap(θ_d − θ) with Δ = reference − robot.  Every ``step`` returns STOP for non-finite input, so no
NaN leaves this module.  The laws themselves do not saturate; :class:`TrajectoryTracker` (what a control loop calls) applies
:func:`qbotd.core.kinematics.limit_command` and compensates the zero-order hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from qbotd.behaviors.trajectories import ReferenceState, Trajectory
from qbotd.core.commands import STOP, VelocityCommand
from qbotd.core.geometry import Pose2D, wrap_angle
from qbotd.core.kinematics import LimitedCommand, integrate_arc, limit_command
from qbotd.core.robot import DriverLimits


def tracking_error(pose: Pose2D, ref: ReferenceState) -> tuple[float, float, float]:
    """(e1, e2, e3): the reference seen from the robot (forward m, left m, heading rad)."""
    dx, dy = ref.x_m - pose.x_m, ref.y_m - pose.y_m
    c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
    return c * dx + s * dy, -s * dx + c * dy, wrap_angle(ref.theta_rad - pose.theta_rad)


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _inputs_finite(pose: Pose2D, ref: ReferenceState) -> bool:
    return _finite(pose.x_m, pose.y_m, pose.theta_rad, ref.x_m, ref.y_m, ref.dx_mps, ref.dy_mps, ref.ddx_mps2, ref.ddy_mps2)


def _sinc(x: float) -> float:
    """sin(x)/x, 1 at 0 (series below 1e-4 rad where the quotient loses digits)."""
    if abs(x) < 1e-4:
        return 1.0 - x * x / 6.0
    return math.sin(x) / x


@dataclass(frozen=True, slots=True)
class LinearGains:
    """Approximate-linearization design: damping ζ ∈ (0, 1) and natural frequency a > 0 (rad/s)."""

    zeta: float = 0.7
    a_radps: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.zeta) and 0.0 < self.zeta < 1.0):
            raise ValueError(f"zeta must be in (0, 1), got {self.zeta}")
        if not (math.isfinite(self.a_radps) and self.a_radps > 0.0):
            raise ValueError(f"a must be > 0 rad/s, got {self.a_radps}")

    def gains(self, ref: ReferenceState) -> tuple[float, float, float]:
        """(k1, k2, k3) for the reference's v_d, ω_d (seed eq. 17–18)."""
        v_d = ref.speed_mps
        if v_d < 1e-6:
            raise ValueError(f"the linear law needs v_d != 0 (k2 = (a^2 - w_d^2)/v_d), got v_d = {v_d:g} m/s")
        k13 = 2.0 * self.zeta * self.a_radps
        return k13, (self.a_radps**2 - ref.angular_radps**2) / v_d, k13


@dataclass(frozen=True, slots=True)
class NonlinearGains:
    """Nonlinear tracking design: damping ζ ∈ (0, 1) and b > 0 (1/m²)."""

    zeta: float = 0.7
    b: float = 3.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.zeta) and 0.0 < self.zeta < 1.0):
            raise ValueError(f"zeta must be in (0, 1), got {self.zeta}")
        if not (math.isfinite(self.b) and self.b > 0.0):
            raise ValueError(f"b must be > 0, got {self.b}")

    def gains(self, ref: ReferenceState) -> tuple[float, float, float]:
        """(k1, k2, k3) = (2ζ√(ω_d² + b v_d²), b, same as k1) (seed eq. 15–16)."""
        k13 = 2.0 * self.zeta * math.sqrt(ref.angular_radps**2 + self.b * ref.speed_mps**2)
        return k13, self.b, k13


@dataclass(frozen=True, slots=True)
class DflGains:
    """PD gains of dynamic feedback linearization (1/s², 1/s); default poles match ζ = 0.7, a = 1."""

    kp1: float = 1.0
    kd1: float = 1.4
    kp2: float = 1.0
    kd2: float = 1.4

    def __post_init__(self) -> None:
        for name in ("kp1", "kd1", "kp2", "kd2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be > 0, got {value}")

    @classmethod
    def from_design(cls, zeta: float, a_radps: float) -> DflGains:
        """k_p = a², k_d = 2ζa: each axis has the polynomial λ² + 2ζaλ + a²."""
        design = LinearGains(zeta, a_radps)
        return cls(design.a_radps**2, 2 * design.zeta * design.a_radps, design.a_radps**2, 2 * design.zeta * design.a_radps)


def linear_law(pose: Pose2D, ref: ReferenceState, gains: LinearGains) -> VelocityCommand:
    """Approximate linearization (seed eq. 23–25, gains eq. 17–18)."""
    if not _inputs_finite(pose, ref):
        return STOP
    e1, e2, e3 = tracking_error(pose, ref)
    k1, k2, k3 = gains.gains(ref)
    return VelocityCommand(ref.speed_mps * math.cos(e3) + k1 * e1, ref.angular_radps + k2 * e2 + k3 * e3)


def nonlinear_law(pose: Pose2D, ref: ReferenceState, gains: NonlinearGains) -> VelocityCommand:
    """Nonlinear tracking (seed eq. 15–16, 26)."""
    if not _inputs_finite(pose, ref):
        return STOP
    e1, e2, e3 = tracking_error(pose, ref)
    k1, k2, k3 = gains.gains(ref)
    v_d = ref.speed_mps
    return VelocityCommand(v_d * math.cos(e3) + k1 * e1, ref.angular_radps + k2 * v_d * _sinc(e3) * e2 + k3 * e3)


def dfl_law(pose: Pose2D, xi_mps: float, ref: ReferenceState, gains: DflGains) -> tuple[float, float]:
    """Dynamic feedback linearization (seed eq. 8–14): (ξ̇ m/s², ω rad/s) for compensator state ξ.

    ``xi_mps`` must already be away from zero (see :class:`DynamicFeedbackLinearization`).
    """
    c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
    u1 = ref.ddx_mps2 + gains.kp1 * (ref.x_m - pose.x_m) + gains.kd1 * (ref.dx_mps - xi_mps * c)
    u2 = ref.ddy_mps2 + gains.kp2 * (ref.y_m - pose.y_m) + gains.kd2 * (ref.dy_mps - xi_mps * s)
    return u1 * c + u2 * s, (u2 * c - u1 * s) / xi_mps


class TrackingController(Protocol):
    """A tracking law with optional internal state, usable by a discrete loop or an ODE solver."""

    name: str

    def reset(self, ref: ReferenceState) -> None:
        """Start a run whose reference begins at ``ref``."""

    def step(self, pose: Pose2D, ref: ReferenceState, dt_s: float) -> VelocityCommand:
        """Command to hold for the next ``dt_s`` (zero-order hold); advances the internal state."""

    def initial_state(self, ref: ReferenceState) -> tuple[float, ...]:
        """The internal state a run starts with (empty for static laws)."""

    def continuous(
        self, pose: Pose2D, state: tuple[float, ...], ref: ReferenceState
    ) -> tuple[VelocityCommand, tuple[float, ...]]:
        """Continuous-time law: the command and the internal state's time derivative."""


class StaticTracker:
    """A memoryless law (``linear`` or ``nonlinear``) behind the controller interface."""

    def __init__(self, name: str, gains: LinearGains | NonlinearGains) -> None:
        self.name = name
        self.gains = gains

    def _law(self, pose: Pose2D, ref: ReferenceState) -> VelocityCommand:
        if isinstance(self.gains, LinearGains):
            return linear_law(pose, ref, self.gains)
        return nonlinear_law(pose, ref, self.gains)

    def reset(self, ref: ReferenceState) -> None:
        if isinstance(self.gains, LinearGains):
            self.gains.gains(ref)  # rejects v_d = 0 before the run starts

    def step(self, pose: Pose2D, ref: ReferenceState, dt_s: float) -> VelocityCommand:
        return self._law(pose, ref)

    def initial_state(self, ref: ReferenceState) -> tuple[float, ...]:
        return ()

    def continuous(
        self, pose: Pose2D, state: tuple[float, ...], ref: ReferenceState
    ) -> tuple[VelocityCommand, tuple[float, ...]]:
        return self._law(pose, ref), ()


class DynamicFeedbackLinearization:
    """DFL with its compensator ξ = v, guarded away from the ξ = 0 singularity and from windup.

    ξ is confined to ``xi_min_mps ≤ |ξ| ≤ xi_max_mps`` (sign kept; ξ = 0 exactly counts as forward).
    The same confinement is applied in :meth:`continuous` (ξ̇ = 0 when it would push out), so the
    discrete loop and an ODE solver integrate the same closed loop.
    """

    name = "dfl"

    def __init__(self, gains: DflGains, xi_max_mps: float, xi_min_mps: float = 0.05) -> None:
        if not (math.isfinite(xi_min_mps) and xi_min_mps > 0.0):
            raise ValueError(f"xi_min_mps must be > 0, got {xi_min_mps}")
        if not (math.isfinite(xi_max_mps) and xi_max_mps > xi_min_mps):
            raise ValueError(f"xi_max_mps must be > xi_min_mps = {xi_min_mps}, got {xi_max_mps}")
        self.gains = gains
        self.xi_min_mps = xi_min_mps
        self.xi_max_mps = xi_max_mps
        self.xi_mps = xi_min_mps
        self.xi_dot_mps2 = 0.0

    def _confine(self, xi: float, sign: float) -> float:
        if not math.isfinite(xi):
            xi = sign * self.xi_min_mps
        sign = sign if abs(xi) < self.xi_min_mps else math.copysign(1.0, xi)
        return sign * min(max(abs(xi), self.xi_min_mps), self.xi_max_mps)

    def initial_state(self, ref: ReferenceState) -> tuple[float, ...]:
        return (self._confine(ref.speed_mps, 1.0),)

    def reset(self, ref: ReferenceState) -> None:
        (self.xi_mps,) = self.initial_state(ref)
        self.xi_dot_mps2 = 0.0

    def step(self, pose: Pose2D, ref: ReferenceState, dt_s: float) -> VelocityCommand:
        if not (_inputs_finite(pose, ref) and math.isfinite(dt_s)):
            return STOP
        xi = self.xi_mps
        sign = math.copysign(1.0, xi)
        # Midpoint rule: the held command serves the whole period, so the law is evaluated with ξ
        # predicted to the period's midpoint (from the previous ξ̇), and ξ advances by that slope.
        xi_mid = self._confine(xi + 0.5 * dt_s * self.xi_dot_mps2, sign)
        xi_dot, omega = dfl_law(pose, xi_mid, ref, self.gains)
        self.xi_mps = self._confine(xi + dt_s * xi_dot, sign)
        self.xi_dot_mps2 = xi_dot
        return VelocityCommand(self._confine(xi + 0.5 * dt_s * xi_dot, sign), omega)

    def continuous(
        self, pose: Pose2D, state: tuple[float, ...], ref: ReferenceState
    ) -> tuple[VelocityCommand, tuple[float, ...]]:
        xi = self._confine(state[0], math.copysign(1.0, state[0]) if state[0] != 0.0 else 1.0)
        xi_dot, omega = dfl_law(pose, xi, ref, self.gains)
        outward = xi_dot * math.copysign(1.0, xi)
        if (abs(xi) >= self.xi_max_mps and outward > 0.0) or (abs(xi) <= self.xi_min_mps and outward < 0.0):
            xi_dot = 0.0
        return VelocityCommand(xi, omega), (xi_dot,)


CONTROLLERS = ("dfl", "linear", "nonlinear")


def make_controller(
    name: str,
    xi_max_mps: float,
    zeta: float = 0.7,
    a_radps: float = 1.0,
    b: float = 3.0,
) -> TrackingController:
    """``dfl`` | ``linear`` | ``nonlinear`` with the seed's design (ζ, a) and b for the nonlinear law."""
    if name == "dfl":
        return DynamicFeedbackLinearization(DflGains.from_design(zeta, a_radps), xi_max_mps)
    if name == "linear":
        return StaticTracker(name, LinearGains(zeta, a_radps))
    if name == "nonlinear":
        return StaticTracker(name, NonlinearGains(zeta, b))
    raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)}, got {name!r}")


class TrajectoryTracker:
    """One control period of trajectory tracking: pose and time in, limited wheel command out.

    Zero-order-hold compensation (on by default): a command is held for the whole period
    [t, t + dt), so it is best computed for the period's midpoint.  The law is evaluated with the
    reference at t + dt/2 and the pose predicted dt/2 ahead along the arc of the previous command.
    Without it a curving reference lags by half a period (≈ 2.5 mm on the seed's figure-8 at 50 Hz);
    with it the residual is second order in dt.
    """

    def __init__(
        self,
        trajectory: Trajectory,
        controller: TrackingController,
        limits: DriverLimits,
        zoh_compensation: bool = True,
    ) -> None:
        self.trajectory = trajectory
        self.controller = controller
        self.limits = limits
        self.zoh_compensation = zoh_compensation
        self.last = limit_command(STOP, limits)
        self.reset()

    def reset(self) -> None:
        """Start again from t = 0 (the internal state is set from the reference's start)."""
        self.controller.reset(self.trajectory.at(0.0))
        self.last = limit_command(STOP, self.limits)

    def step(self, pose: Pose2D, t_s: float, dt_s: float) -> LimitedCommand:
        """The wheel command to hold over [t_s, t_s + dt_s)."""
        if not (_finite(pose.x_m, pose.y_m, pose.theta_rad, t_s, dt_s) and dt_s > 0.0):
            self.last = limit_command(STOP, self.limits)
            return self.last
        try:
            if self.zoh_compensation:
                held = self.last.command
                t_s += 0.5 * dt_s
                if not math.isfinite(t_s):
                    raise OverflowError("time overflows")
                pose = integrate_arc(pose, held.linear_mps, held.angular_radps, 0.5 * dt_s)
            command = self.controller.step(pose, self.trajectory.at(t_s), dt_s)
        except (ArithmeticError, ValueError):
            # Absurd input (e.g. a period of 1e308 s) overflows the maths: stop, never raise.
            command = STOP
        self.last = limit_command(command, self.limits)
        return self.last
