"""The sphere-visibility fast path gives exactly what the generic frame functions give.

``sphere_visibility_of`` writes the world → optical transform out once for its 17 samples and
the room test skips segments with both ends inside the room; here the sample loop is kept in its
generic form (``world_to_optical``, ``project_point``, ``in_image``) and the room test is compared
with the four-wall test it short-cuts, on seeded random scenes — bit for bit, since the sensor's noise and the fleet's
runs depend on every digit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from qbotd.core.camera import CameraIntrinsics, CameraMount
from qbotd.core.geometry import Pose2D
from qbotd.world.projection import (
    _RINGS,
    _clearly_whole,
    _cross,
    _crosses_room_walls,
    _normalise,
    _occluder_candidates,
    _segment_crosses_room,
    camera_origin_world,
    in_image,
    line_of_sight_blocker,
    project_point,
    project_world_sphere,
    sphere_visibility,
    world_to_optical,
)
from qbotd.world.scene import Box, CameraPose, CircularChamber, Cylinder, RectRoom, Scene, Sphere

INTR = CameraIntrinsics()
MOUNT = CameraMount()


def _visibility_reference(camera: CameraPose, scene: Scene, sphere: Sphere) -> tuple[float, float, str, float, float]:
    """The sample loop in its generic form (as it was before the transform was inlined)."""
    cam = camera_origin_world(camera)
    centre = (sphere.x_m, sphere.y_m, sphere.z_m)
    scene = _occluder_candidates(scene, cam, sphere)
    w = tuple(centre[i] - cam[i] for i in range(3))
    dist = math.sqrt(sum(v * v for v in w))
    wn = (w[0] / dist, w[1] / dist, w[2] / dist)
    ref = (0.0, 0.0, 1.0) if abs(wn[2]) < 0.9 else (1.0, 0.0, 0.0)
    e1 = _normalise(_cross(wn, ref))
    e2 = _cross(wn, e1)
    r = sphere.radius_m
    in_img = vis = su = sv = 0.0
    blockers: dict[str, float] = {}
    for rho, count, weight in _RINGS:
        for i in range(count):
            phi = 2 * math.pi * i / count
            a, b = rho * math.cos(phi), rho * math.sin(phi)
            n = math.sqrt(max(1.0 - rho * rho, 0.0))
            p = (
                centre[0] + (r - 1e-3) * (a * e1[0] + b * e2[0] - n * wn[0]),
                centre[1] + (r - 1e-3) * (a * e1[1] + b * e2[1] - n * wn[1]),
                centre[2] + (r - 1e-3) * (a * e1[2] + b * e2[2] - n * wn[2]),
            )
            uv = project_point(INTR, *world_to_optical(camera, *p))
            wgt = weight / count
            if uv is None or not in_image(INTR, *uv):
                continue
            in_img += wgt
            blocker = line_of_sight_blocker(scene, cam, p, ignore=sphere)
            if blocker is None:
                vis += wgt
                su += wgt * uv[0]
                sv += wgt * uv[1]
            else:
                blockers[blocker] = blockers.get(blocker, 0.0) + wgt
    worst = max(blockers, key=lambda k: blockers[k]) if blockers else ""
    return in_img, vis, worst, su / vis if vis > 0 else math.nan, sv / vis if vis > 0 else math.nan


def _random_case(rng: np.random.Generator) -> tuple[CameraPose, Scene, Sphere]:
    tx, ty = (float(v) for v in rng.uniform(-2.0, 2.0, 2))
    ball = Sphere(tx, ty, 0.12, 0.12, (255, 0, 0), True)
    others = [Sphere(float(x), float(y), 0.1, 0.1, (0, 255, 0)) for x, y in rng.uniform(-2.5, 2.5, (int(rng.integers(0, 3)), 2))]
    cyl = tuple(Cylinder(float(x), float(y), 0.175, 0.45, (0, 0, 0), f"r{i}")
                for i, (x, y) in enumerate(rng.uniform(-2.5, 2.5, (int(rng.integers(0, 8)), 2))))
    boxes = tuple(Box(float(x), float(y), 0.3, 0.5, 0.4, (9, 9, 9), float(rng.uniform(0, 3)))
                  for x, y in rng.uniform(-2.5, 2.5, (int(rng.integers(0, 2)), 2)))
    room = RectRoom(-3.0, -3.0, 3.0, 3.0, 1.0, (200, 200, 200)) if rng.random() < 0.8 else None
    chamber = CircularChamber(0.0, 0.0, 3.2, 1.0, (100, 100, 100)) if rng.random() < 0.1 else None
    cx, cy = (float(v) for v in rng.uniform(-3.3, 3.3, 2))  # sometimes outside the room
    look = math.atan2(ty - cy, tx - cx) + float(rng.normal(0.0, 0.6))
    camera = CameraPose(Pose2D(cx, cy, look), MOUNT.height_m, MOUNT.forward_m, MOUNT.tilt_rad)
    return camera, Scene((ball, *others), cyl, boxes, room, chamber), ball


@pytest.mark.parametrize("seed", range(4))
def test_visibility_equals_the_generic_sample_loop(seed: int) -> None:
    rng = np.random.default_rng(seed)
    sampled = partial = 0
    for _ in range(1500):
        camera, scene, ball = _random_case(rng)
        got = sphere_visibility(INTR, camera, scene, ball)
        proj = project_world_sphere(INTR, camera, ball)
        cam = camera_origin_world(camera)
        if proj is None or _clearly_whole(INTR, proj, _occluder_candidates(scene, cam, ball), cam, ball):
            continue  # behind the camera or the whole-ball fast path: nothing sampled
        sampled += 1
        want = _visibility_reference(camera, scene, ball)
        # repr: bit for bit, NaN (nothing visible) included
        assert repr((got.in_image_fraction, got.visible_fraction, got.blocker, got.visible_u_px, got.visible_v_px)) == repr(want)
        partial += 0.0 < got.visible_fraction < 1.0
    assert sampled > 200 and partial > 50  # the loop, occluders and borders were exercised


def test_room_shortcut_equals_the_four_wall_test() -> None:
    rng = np.random.default_rng(7)
    room = RectRoom(-2.0, -1.5, 2.5, 3.0, 1.0, (0, 0, 0))
    scene = Scene(room=room)
    crossings = 0
    for _ in range(20000):
        p0 = (float(rng.uniform(-3, 3.5)), float(rng.uniform(-2.5, 4)), float(rng.uniform(-0.2, 1.3)))
        p1 = (float(rng.uniform(-3, 3.5)), float(rng.uniform(-2.5, 4)), float(rng.uniform(-0.2, 1.3)))
        if rng.random() < 0.1:  # on a wall plane exactly
            p1 = (room.max_x_m, p1[1], p1[2])
        want = _crosses_room_walls(p0, p1, room)
        assert _segment_crosses_room(p0, p1, scene) == want
        crossings += want
    assert 2000 < crossings < 18000
