"""The ball's position from its blob: the centroid of a sphere's image is not its centre's
projection off axis; ``sphere_centre_pixel`` inverts the exact projection, and the pipeline's
positions on rendered frames carry no sideways bias."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qbotd.core.camera import CameraIntrinsics, sphere_centre_pixel
from qbotd.testing.vision import frame, make_pipeline
from qbotd.world import synthetic
from qbotd.world.projection import project_sphere


@pytest.mark.parametrize("range_m", [0.6, 1.0, 3.0])
@pytest.mark.parametrize("azimuth_rad", [0.0, 0.15, -0.3, 0.5])
@pytest.mark.parametrize("elevation_rad", [0.0, 0.2, -0.35])
def test_inverts_the_exact_sphere_projection(range_m: float, azimuth_rad: float, elevation_rad: float) -> None:
    intr = CameraIntrinsics()
    c = (
        range_m * math.sin(azimuth_rad) * math.cos(elevation_rad),
        range_m * math.sin(elevation_rad),
        range_m * math.cos(azimuth_rad) * math.cos(elevation_rad),
    )
    p = project_sphere(intr, c, 0.12)
    assert p is not None
    u, v = sphere_centre_pixel(intr, p.u_px, p.v_px, 0.12, p.range_m)
    assert math.hypot(u - p.center_u_px, v - p.center_v_px) < 1e-6
    if abs(azimuth_rad) >= 0.3 and range_m <= 1.0:
        # ...and there was something to correct: the centroid sits over a pixel further out.
        assert math.hypot(p.u_px - p.center_u_px, p.v_px - p.center_v_px) > 1.0


def test_on_axis_and_degenerate_inputs_are_unchanged() -> None:
    intr = CameraIntrinsics()
    assert sphere_centre_pixel(intr, intr.cx_px, intr.cy_px, 0.12, 1.0) == (intr.cx_px, intr.cy_px)
    assert sphere_centre_pixel(intr, 500.0, 100.0, 0.12, 0.1) == (500.0, 100.0)  # inside the ball
    assert sphere_centre_pixel(intr, 500.0, 100.0, 0.12, math.nan) == (500.0, 100.0)


def test_pipeline_positions_have_no_sideways_bias_off_axis() -> None:
    """Rendered frames, balls more than 0.25 rad off axis: the error across the line of sight
    was 2.1 mm median (5.1 mm max) with the centroid's ray; the corrected ray is exact."""
    pipe = make_pipeline()
    across = []
    for i, f in enumerate(synthetic.frames(CameraIntrinsics(), 60, seed=3)):
        t = pipe.process(frame(f.rgb, f.depth_mm, i)).target
        if not t.detected or not math.isfinite(t.range_m) or abs(f.bearing_rad) < 0.25:
            continue
        b = f.bearing_rad  # from the camera, 0.10 m ahead of the robot centre
        across.append(abs(-math.sin(b) * (t.x_m - 0.10) + math.cos(b) * t.y_m))
    assert len(across) >= 15
    assert float(np.median(across)) < 0.001
    assert max(across) < 0.0025
