"""Behavior settings: the ``[control]`` table of ``robot.toml``, ``[formation]`` and ``[encircle]`` of ``fleet.toml``."""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

NonNegative = Annotated[float, msgspec.Meta(ge=0.0)]
Positive = Annotated[float, msgspec.Meta(gt=0.0)]


class ControlSettings(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """Gains and set-points of the vision-based laws (SI units)."""

    rate_hz: Annotated[float, msgspec.Meta(ge=10.0, le=1000.0)] = 50.0
    """Control ticks per second; below 10 Hz a command is held too long between decisions."""
    turn_gain: NonNegative = 1.5
    """Turn-in-place gain (seed eq. 3–4): wheel speed per unit of normalised bearing, m/s."""
    k_omega: NonNegative = 2.0
    """Pursuit heading gain K_ω, 1/s (ω = −K_ω atan(ξx/f))."""
    k_v: NonNegative = 1.2
    """Pursuit speed gain K_v, 1/s (v = K_v (d − d_goal))."""
    standoff_m: Annotated[float, msgspec.Meta(ge=0.3, le=4.0)] = 0.8
    max_linear_mps: Annotated[float, msgspec.Meta(gt=0.0, le=0.7)] = 0.7
    obstacle_stop_m: NonNegative = 0.35
    """Stop forward motion when the corridor is blocked closer than this, m."""
    obstacle_slow_m: NonNegative = 0.9
    """Start slowing and steering around obstacles at this range, m."""
    search_direction: Literal["ccw", "cw", "last_seen"] = "last_seen"
    search_rate_radps: Annotated[float, msgspec.Meta(gt=0.0, le=3.14)] = 1.0
    """Detection mode's turn in place, rad/s.  1.0 (1.9° per 30 Hz frame): a fleet whose cameras
    all start facing away finds the ball within ~5 s instead of ~9 s at 0.6, so it encircles
    within the 20 s settling time (docs/fleet.md, "Against the targets")."""
    tracking_zeta: Annotated[float, msgspec.Meta(gt=0.0, lt=1.0)] = 0.7
    """Trajectory tracking damping ζ (seed eq. 15–18), in (0, 1)."""
    tracking_a_radps: Positive = 1.0
    """Trajectory tracking natural frequency a, rad/s (seed eq. 17–18; DFL: k_p = a², k_d = 2ζa)."""
    tracking_b: Positive = 3.0
    """Nonlinear tracking gain b (seed eq. 15–16); 3 makes it match the linear design on the seed circle."""
    pursuit_feedforward: bool = True
    """Add the target's estimated receding speed to the pursuit speed (holds the stand-off on a
    moving target); False = the plain proportional law v = K_v (d − d_goal)."""
    pursuit_max_reverse_mps: Annotated[float, msgspec.Meta(ge=0.0, le=0.7)] = 0.5
    """Pursuit may back away from a target closer than the stand-off at up to this speed, m/s
    (0 = never reverse: v = K_v (d − d_goal) clamped at zero)."""
    pursuit_range_filter: Literal["kalman", "lowpass"] = "kalman"
    """How the pursuit estimates range and the target's line-of-sight speed: a Kalman filter with
    the Kinect noise model and odometry (default), or the older low-pass of frame differences."""
    pursuit_brake_fraction: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] = 0.8
    """Fraction of the base's acceleration limit the pursuit's braking curve plans with."""
    pursuit_rate_filter: Annotated[float, msgspec.Meta(gt=0.0, le=1.0)] = 0.3
    """Weight of each new range-rate sample in the pursuit feed-forward's low-pass filter."""


class FormationSection(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """The ``[formation]`` table of ``fleet.toml``: the shape the fleet keeps around the target."""

    shape: Literal["line", "triangle", "circle"] = "circle"
    spacing_m: Annotated[float, msgspec.Meta(gt=0.0, le=10.0)] = 0.8
    gain: Positive = 0.8


class EncircleSection(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """The ``[encircle]`` table of ``fleet.toml``: the circle the fleet closes around the target."""

    radius_m: Annotated[float, msgspec.Meta(gt=0.2, le=10.0)] = 1.0
    angular_speed_radps: Annotated[float, msgspec.Meta(ge=-1.0, le=1.0)] = 0.0
    radial_gain: Positive = 1.0
    spacing_gain: Positive = 2.5
    safety_distance_m: Annotated[float, msgspec.Meta(gt=0.0, le=5.0)] = 0.45
    target_clearance_m: Annotated[float, msgspec.Meta(gt=0.0, le=5.0)] = 0.45
