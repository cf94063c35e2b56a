"""Exact sphere projection and line-of-sight geometry, checked against independent computations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qbotd.core.camera import CameraIntrinsics, CameraMount, optical_to_robot, robot_to_optical
from qbotd.core.geometry import Pose2D
from qbotd.world.projection import (
    camera_origin_world,
    line_of_sight_blocker,
    optical_to_world,
    project_point,
    project_sphere,
    sphere_visibility,
    world_to_optical,
)
from qbotd.world.scene import Box, CameraPose, Cylinder, RectRoom, Scene, Sphere

INTR = CameraIntrinsics()


def _brute_force_ellipse(center: tuple[float, float, float], r: float, step: float = 0.25) -> tuple[float, float, float]:
    """Centroid and area of the sphere's image by testing a fine pixel grid against the tangent cone."""
    cx, cy, cz = center
    d2 = cx * cx + cy * cy + cz * cz
    us = np.arange(0, 640, step)
    vs = np.arange(0, 480, step)
    x = (us[None, :] - INTR.cx_px) / INTR.fx_px
    y = (vs[:, None] - INTR.cy_px) / INTR.fy_px
    dot = x * cx + y * cy + cz
    inside = (dot > 0) & (dot * dot >= (x * x + y * y + 1) * (d2 - r * r))
    vv, uu = np.nonzero(inside)
    return float(us[uu].mean()), float(vs[vv].mean()), float(inside.sum() * step * step)


@pytest.mark.parametrize("center", [(0.0, 0.0, 2.0), (0.6, -0.3, 1.5), (-1.0, 0.5, 2.2), (0.2, 0.25, 1.0)])
def test_sphere_ellipse_matches_brute_force(center: tuple[float, float, float]) -> None:
    proj = project_sphere(INTR, center, 0.12)
    assert proj is not None
    u, v, area = _brute_force_ellipse(center, 0.12)
    assert abs(proj.u_px - u) < 0.05 and abs(proj.v_px - v) < 0.05
    assert abs(proj.area_px - area) / area < 0.005
    assert abs(proj.radius_px - math.sqrt(area / math.pi)) < 0.05
    # the blob centroid lies farther from the principal point than the projected centre
    off_c = math.hypot(proj.center_u_px - INTR.cx_px, proj.center_v_px - INTR.cy_px)
    off_b = math.hypot(proj.u_px - INTR.cx_px, proj.v_px - INTR.cy_px)
    assert off_b >= off_c
    assert proj.semi_major_px >= proj.semi_minor_px
    assert abs(math.pi * proj.semi_major_px * proj.semi_minor_px - proj.area_px) / proj.area_px < 1e-6


def test_on_axis_sphere_is_a_circle_of_tan_half_angle() -> None:
    proj = project_sphere(INTR, (0.0, 0.0, 2.0), 0.12)
    assert proj is not None
    expected = INTR.fx_px * 0.12 / math.sqrt(2.0**2 - 0.12**2)
    assert abs(proj.radius_px - expected) < 1e-9
    assert abs(proj.semi_major_px - proj.semi_minor_px) < 1e-9
    assert proj.surface_z_m == pytest.approx(1.88)
    assert proj.range_m == pytest.approx(2.0)


def test_sphere_not_in_front_has_no_ellipse() -> None:
    assert project_sphere(INTR, (0.0, 0.0, 0.1), 0.12) is None
    assert project_sphere(INTR, (0.0, 0.0, -2.0), 0.12) is None


@settings(max_examples=60, deadline=None)
@given(
    st.floats(-5, 5), st.floats(-5, 5), st.floats(-math.pi, math.pi), st.floats(0.0, 0.5),
    st.floats(-3, 3), st.floats(-3, 3), st.floats(0, 2),
)
def test_world_optical_round_trip(x: float, y: float, th: float, tilt: float, px: float, py: float, pz: float) -> None:
    camera = CameraPose(Pose2D(x, y, th), 0.3, 0.1, tilt)
    o = world_to_optical(camera, px, py, pz)
    back = optical_to_world(camera, *o)
    assert np.allclose(back, (px, py, pz), atol=1e-9)
    # the camera's own origin is the optical frame's origin
    assert np.allclose(world_to_optical(camera, *camera_origin_world(camera)), (0, 0, 0), atol=1e-12)


def test_frames_agree_with_camera_model() -> None:
    mount = CameraMount(0.3, 0.1, 0.2)
    camera = CameraPose(Pose2D(), mount.height_m, mount.forward_m, mount.tilt_rad)
    assert np.allclose(world_to_optical(camera, 2.0, 0.5, 0.1), robot_to_optical(mount, 2.0, 0.5, 0.1))
    assert np.allclose(optical_to_world(camera, 0.1, 0.2, 1.0), optical_to_robot(mount, 0.1, 0.2, 1.0))
    # a point straight ahead on the optical axis lands on the principal point
    uv = project_point(INTR, *world_to_optical(CameraPose(Pose2D()), 3.0, 0.0, 0.3))
    assert uv == pytest.approx((INTR.cx_px, INTR.cy_px))
    assert project_point(INTR, 0.0, 0.0, -1.0) is None


def test_line_of_sight_blockers() -> None:
    scene = Scene(
        cylinders=(Cylinder(1.0, 0.0, 0.175, 0.45, (0, 0, 0)),),
        boxes=(Box(0.0, 2.0, 0.4, 0.4, 0.3, (0, 0, 0)),),
        room=RectRoom(-3, -3, 3, 3, 1.0),
        spheres=(Sphere(0.0, -1.0, 0.2, 0.1, (255, 0, 0)),),
    )
    cam = (0.0, 0.0, 0.3)
    assert line_of_sight_blocker(scene, cam, (2.0, 0.0, 0.12)) == "cylinder"
    assert line_of_sight_blocker(scene, cam, (2.0, 0.0, 0.7)) is None  # over the cylinder's top
    assert line_of_sight_blocker(scene, cam, (0.0, 2.5, 0.12)) == "box"
    assert line_of_sight_blocker(scene, cam, (4.0, 1.0, 0.5)) == "wall"
    assert line_of_sight_blocker(scene, cam, (4.0, 1.0, 1.5)) is None  # over the wall
    assert line_of_sight_blocker(scene, cam, (0.0, -2.0, 0.15)) == "sphere"
    assert line_of_sight_blocker(scene, cam, (1.0, 1.0, 0.12)) is None


def test_sphere_visibility_fractions() -> None:
    ball = Sphere(3.0, 0.0, 0.12, 0.12, (230, 200, 20), True)
    camera = CameraPose(Pose2D())
    clear = sphere_visibility(INTR, camera, Scene(spheres=(ball,)), ball)
    assert clear.in_image_fraction == pytest.approx(1.0) and clear.visible_fraction == pytest.approx(1.0)
    assert clear.projection is not None and abs(clear.visible_u_px - clear.projection.u_px) < 1.0
    hidden = sphere_visibility(INTR, camera, Scene(spheres=(ball,), cylinders=(Cylinder(1.5, 0, 0.175, 0.45, (0, 0, 0)),)), ball)
    assert hidden.visible_fraction == 0.0 and hidden.blocker == "cylinder"
    # half hidden by a thin pole: part visible, centroid shifted to the visible side
    pole = Box(1.5, 0.04, 0.08, 0.08, 1.0, (0, 0, 0))
    half = sphere_visibility(INTR, camera, Scene(spheres=(ball,), boxes=(pole,)), ball)
    assert 0.1 < half.visible_fraction < 0.95 and half.blocker == "box"
    # off the image: right at the edge of the field of view
    # (centre on the right image edge: optical x = z·(W − 1 − cx)/f with z = 2.0 − 0.1)
    edge = Sphere(2.0, -1.9 * 320.0 / 525.0, 0.3, 0.12, (230, 200, 20), True)
    part = sphere_visibility(INTR, camera, Scene(spheres=(edge,)), edge)
    assert 0.2 < part.in_image_fraction < 0.8
    behind = Sphere(-2.0, 0.0, 0.12, 0.12, (230, 200, 20), True)
    assert sphere_visibility(INTR, camera, Scene(spheres=(behind,)), behind).projection is None
