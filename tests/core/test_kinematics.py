"""Conversions, saturation, arcs and angle wrapping: properties that must hold for every input."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from qbotd.core.commands import VelocityCommand
from qbotd.core.geometry import Pose2D, wrap_angle
from qbotd.core.kinematics import (
    base_wheel_speeds,
    body_to_wheels,
    integrate_arc,
    limit_command,
    max_linear_for_turn,
    saturate_wheels,
    wheels_to_body,
)
from qbotd.core.robot import DriverLimits

speeds = st.floats(-5.0, 5.0, allow_nan=False)
bases = st.floats(0.05, 1.0)
anything = st.floats(allow_nan=True, allow_infinity=True)
LIMITS = DriverLimits()


@given(speeds, speeds, bases)
def test_body_wheels_round_trip(v: float, w: float, b: float) -> None:
    left, right = body_to_wheels(v, w, b)
    assert math.isclose(right - left, w * b, abs_tol=1e-9)
    v2, w2 = wheels_to_body(left, right, b)
    assert math.isclose(v2, v, abs_tol=1e-9) and math.isclose(w2, w, abs_tol=1e-8)


def test_wheel_convention_matches_rep103() -> None:
    # Turning counter-clockwise (ω > 0) means the right wheel runs faster.
    left, right = body_to_wheels(0.0, 1.0, 0.235)
    assert right > 0 > left and math.isclose(right, 0.1175)


@given(speeds, speeds, st.floats(0.1, 1.0))
def test_saturation_keeps_curvature_and_limit(left: float, right: float, cap: float) -> None:
    sl, sr, saturated = saturate_wheels(left, right, cap)
    assert max(abs(sl), abs(sr)) <= cap
    assert saturated == (max(abs(left), abs(right)) > cap)
    # Same direction of travel and the same ratio: the path's curvature is unchanged.
    assert math.isclose(sl * right, sr * left, abs_tol=1e-9)
    assert (sl >= 0) == (left >= 0) or sl == 0
    assert saturate_wheels(sl, sr, cap)[:2] == (sl, sr)


@given(anything, anything)
def test_non_finite_wheels_stop(left: float, right: float) -> None:
    sl, sr, _ = saturate_wheels(left, right, 0.7)
    assert math.isfinite(sl) and math.isfinite(sr)
    if not (math.isfinite(left) and math.isfinite(right)):
        assert (sl, sr) == (0.0, 0.0)


@given(anything, anything)
def test_limit_command_always_within_limits(v: float, w: float) -> None:
    out = limit_command(VelocityCommand(v, w), LIMITS)
    assert out.command.is_finite()
    assert max(abs(out.left_mps), abs(out.right_mps)) <= LIMITS.max_wheel_speed_mps
    assert abs(out.command.angular_radps) <= LIMITS.max_angular_speed_radps + 1e-9
    if abs(v) < 100 and abs(w) < 100 and out.command.linear_mps * v != 0.0:
        # Curvature kept through both the angular cap and the wheel scaling.
        assert math.isclose(out.command.angular_radps * v, out.command.linear_mps * w, rel_tol=1e-7, abs_tol=1e-9)
    if not (math.isfinite(v) and math.isfinite(w)):
        assert out.command == VelocityCommand(0.0, 0.0) and out.saturated


def test_limit_command_passes_feasible_commands_unchanged() -> None:
    out = limit_command(VelocityCommand(0.3, 0.5), LIMITS)
    assert not out.saturated and math.isclose(out.command.linear_mps, 0.3) and math.isclose(out.command.angular_radps, 0.5)


@given(anything, anything)
def test_base_wheel_speeds_always_within_the_wheel_limit(v: float, w: float) -> None:
    left, right, saturated = base_wheel_speeds(v, w, LIMITS)
    assert max(abs(left), abs(right)) <= LIMITS.max_wheel_speed_mps
    if not (math.isfinite(v) and math.isfinite(w)):
        assert (left, right, saturated) == (0.0, 0.0, True)  # NaN must not become a full-rate turn


def test_base_wheel_speeds_clip_the_turn_rate_alone() -> None:
    """The base keeps v when it clips ω (limit_command, the daemon's, keeps the curvature)."""
    cap = LIMITS.max_angular_speed_radps
    left, right, saturated = base_wheel_speeds(0.1, 3.0 * cap, LIMITS)
    v, w = wheels_to_body(left, right, LIMITS.wheel_base_m)
    assert saturated and math.isclose(v, 0.1) and math.isclose(w, cap)
    assert base_wheel_speeds(0.3, 0.5, LIMITS) == (*body_to_wheels(0.3, 0.5, LIMITS.wheel_base_m), False)


@given(st.floats(-3.0, 3.0))
def test_max_linear_for_turn_leaves_room_to_turn(w: float) -> None:
    v = max_linear_for_turn(w, LIMITS)
    if v > 0:
        out = limit_command(VelocityCommand(v, w), LIMITS)
        assert math.isclose(out.command.linear_mps, v, abs_tol=1e-9) or abs(w) > LIMITS.max_angular_speed_radps


@given(st.floats(-1.0, 1.0), st.floats(-3.0, 3.0), st.floats(-math.pi, math.pi), st.floats(0.001, 2.0))
def test_integrate_arc_matches_fine_euler(v: float, w: float, theta: float, dt: float) -> None:
    exact = integrate_arc(Pose2D(0.0, 0.0, theta), v, w, dt)
    pose = Pose2D(0.0, 0.0, theta)
    n = 2000
    for _ in range(n):
        mid = pose.theta_rad + 0.5 * w * dt / n
        pose = Pose2D(pose.x_m + v * dt / n * math.cos(mid), pose.y_m + v * dt / n * math.sin(mid), pose.theta_rad + w * dt / n)
    # Midpoint steps of h = dt/2000 are accurate to ~|v|·|ω|²·dt·h² ≈ 1e-6 m here.
    assert math.isclose(exact.x_m, pose.x_m, abs_tol=2e-6) and math.isclose(exact.y_m, pose.y_m, abs_tol=2e-6)
    assert math.isclose(math.cos(exact.theta_rad - pose.theta_rad), 1.0, abs_tol=1e-12)


@given(st.floats(-1e6, 1e6))
def test_wrap_angle_range_and_congruence(a: float) -> None:
    w = wrap_angle(a)
    assert -math.pi < w <= math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-6) and math.isclose(math.sin(w), math.sin(a), abs_tol=1e-6)
    assert wrap_angle(w) == w


def test_wrap_angle_edges() -> None:
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(0.0) == 0.0
    assert math.isclose(wrap_angle(3 * math.pi / 2), -math.pi / 2)
