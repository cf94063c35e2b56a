"""The seed's turn-in-place law (eq. 3–4) with a normalised argument."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from qbotd.behaviors.turn import pixel_offset_angle, turn_in_place, turn_in_place_wheels
from qbotd.core.camera import CameraIntrinsics
from qbotd.core.robot import DriverLimits

LIMITS = DriverLimits()


def test_seed_equations_with_a_normalised_offset() -> None:
    # Blob right of centre (e > 0): v_R = −g sin e, v_L = g sin e → clockwise turn toward it.
    left, right = turn_in_place_wheels(0.3, 0.5)
    assert math.isclose(left, 0.5 * math.sin(0.3)) and math.isclose(right, -0.5 * math.sin(0.3))


@given(st.floats(-0.55, 0.55), st.floats(0.01, 2.0))
def test_turns_toward_the_target_without_driving(bearing: float, gain: float) -> None:
    out = turn_in_place(bearing, gain, LIMITS)
    assert out.command.linear_mps == 0.0 or abs(out.command.linear_mps) < 1e-12
    assert max(abs(out.left_mps), abs(out.right_mps)) <= LIMITS.max_wheel_speed_mps
    if abs(bearing) > 1e-9:
        assert math.copysign(1.0, out.command.angular_radps) == math.copysign(1.0, bearing)


@given(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5))
def test_larger_offsets_turn_faster(a: float, b: float) -> None:
    # Monotonic in the normalised offset: a pixel offset as a raw sine argument would not be.
    wa, wb = turn_in_place(a, 0.2, LIMITS).command.angular_radps, turn_in_place(b, 0.2, LIMITS).command.angular_radps
    assert (wa - wb) * (a - b) >= 0


def test_pixel_normalisation_maps_the_image_edges_to_quarter_turns() -> None:
    intr = CameraIntrinsics()
    assert math.isclose(pixel_offset_angle(intr.cx_px + 320, intr), math.pi / 2)
    assert math.isclose(pixel_offset_angle(intr.cx_px, intr), 0.0)
    left, right = turn_in_place_wheels(pixel_offset_angle(10_000, intr), 1.0)  # clipped to π/2
    assert (left, right) == (1.0, -1.0)


def test_non_finite_input_stops() -> None:
    assert turn_in_place(math.nan, 1.0, LIMITS).command.angular_radps == 0.0
    assert turn_in_place_wheels(0.2, math.inf) == (0.0, 0.0)
