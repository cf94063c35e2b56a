"""Reference trajectories: analytic derivatives, unicycle inputs, feasibility, bad parameters."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from qbotd.behaviors.trajectories import Circle, FigureEight, feasibility, make_trajectory
from qbotd.core.robot import DriverLimits

radii = st.floats(0.2, 3.0)
gammas = st.floats(0.05, 1.5) | st.floats(-1.5, -0.05)
times = st.floats(0.0, 100.0)


@pytest.mark.parametrize("shape", [Circle, FigureEight])
@given(radius=radii, gamma=gammas, t=times)
def test_derivatives_match_central_differences(shape: type[Circle] | type[FigureEight], radius: float, gamma: float, t: float) -> None:
    traj = shape((0.3, -0.2), radius, gamma)
    h = 1e-5
    a, b, c = traj.at(t - h), traj.at(t), traj.at(t + h)
    scale = radius * max(1.0, gamma * gamma)
    assert math.isclose(b.dx_mps, (c.x_m - a.x_m) / (2 * h), abs_tol=1e-6 * scale)
    assert math.isclose(b.dy_mps, (c.y_m - a.y_m) / (2 * h), abs_tol=1e-6 * scale)
    assert math.isclose(b.ddx_mps2, (c.dx_mps - a.dx_mps) / (2 * h), abs_tol=1e-6 * scale)
    assert math.isclose(b.ddy_mps2, (c.dy_mps - a.dy_mps) / (2 * h), abs_tol=1e-6 * scale)
    # θ_d is the direction of travel and ω_d its rate of change.
    dtheta = math.remainder(c.theta_rad - a.theta_rad, 2 * math.pi) / (2 * h)
    assert math.isclose(b.angular_radps, dtheta, rel_tol=1e-4, abs_tol=1e-4)
    assert b.speed_mps > 0


def test_circle_matches_seed_equations() -> None:
    traj = Circle((1.0, 2.0), 1.5, 0.4)
    ref = traj.at(2.0)
    assert math.isclose(ref.x_m, 1.0 + 1.5 * math.cos(0.8)) and math.isclose(ref.y_m, 2.0 + 1.5 * math.sin(0.8))
    assert math.isclose(ref.speed_mps, 0.6) and math.isclose(ref.angular_radps, 0.4)
    assert math.isclose(math.remainder(ref.theta_rad - (0.8 + math.pi / 2), 2 * math.pi), 0.0, abs_tol=1e-12)
    assert math.isclose(traj.period_s, 2 * math.pi / 0.4)


def test_figure8_matches_seed_equations() -> None:
    traj = FigureEight((0.0, 0.0), 1.0, 0.25)
    ref = traj.at(3.0)
    assert math.isclose(ref.x_m, math.sin(1.5)) and math.isclose(ref.y_m, math.sin(0.75))
    # It crosses itself at the centre with zero curvature.
    assert math.isclose(traj.at(0.0).angular_radps, 0.0, abs_tol=1e-12)
    assert math.isclose(traj.at(traj.period_s / 2).x_m, 0.0, abs_tol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"radius_m": 0.0}, "radius"),
        ({"radius_m": -1.0}, "radius"),
        ({"radius_m": math.nan}, "radius"),
        ({"gamma_radps": 0.0}, "gamma"),
        ({"center": (math.inf, 0.0)}, "center"),
    ],
)
def test_bad_parameters_are_rejected_by_name(kwargs: dict[str, object], word: str) -> None:
    for shape in (Circle, FigureEight):
        with pytest.raises(ValueError, match=word):
            shape(**kwargs)  # type: ignore[arg-type]


def test_make_trajectory_names() -> None:
    assert make_trajectory("circle", (0, 0), 1.0).name == "circle"
    assert make_trajectory("figure8", (0, 0), 1.0).gamma_radps == 0.25
    with pytest.raises(ValueError, match="trajectory"):
        make_trajectory("square", (0, 0), 1.0)


def test_feasibility_against_the_wheel_limit() -> None:
    limits = DriverLimits()
    seed_circle = feasibility(Circle(), limits)
    assert seed_circle.feasible and math.isclose(seed_circle.peak_wheel_mps, 0.5 + 0.5 * limits.wheel_base_m / 2)
    fast = feasibility(Circle(radius_m=2.0, gamma_radps=0.5), limits)
    assert not fast.feasible and "wheel" in fast.reason and fast.peak_wheel_mps > limits.max_wheel_speed_mps
    spin = feasibility(Circle(radius_m=0.05, gamma_radps=4.0), limits)
    assert not spin.feasible and "rad/s" in spin.reason
    assert feasibility(FigureEight(), limits).feasible
