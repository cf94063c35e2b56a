"""Obstacles from the synthetic Kinect's depth: corridor distance, floor removal, free sectors."""

from __future__ import annotations

import math

from qbotd.core.camera import CameraIntrinsics, CameraMount
from qbotd.core.geometry import Pose2D
from qbotd.perception.pipeline import VisionPipeline
from qbotd.perception.settings import VisionSettings
from qbotd.testing.vision import frame, make_pipeline
from qbotd.world.kinect_sensor import KinectNoise
from qbotd.world.render import Renderer
from qbotd.world.scene import Box, CameraPose, Lighting, RectRoom, Scene, Sphere

ROOM = RectRoom(-2.0, -4.0, 3.0, 4.0, height_m=1.2)


def render(scene: Scene, tilt_rad: float = 0.0) -> tuple[object, CameraPose]:
    cam = CameraPose(Pose2D(0.0, 0.0, 0.0), height_m=0.30, forward_m=0.10, tilt_rad=tilt_rad)
    rgb, depth = Renderer(CameraIntrinsics(), KinectNoise.realistic(), seed=2).render(scene, cam)
    return frame(rgb, depth), cam


def pipeline(tilt_rad: float = 0.0) -> VisionPipeline:
    return VisionPipeline(VisionSettings(method="scored"), CameraIntrinsics(), CameraMount(0.30, 0.10, tilt_rad))


def test_box_ahead_in_corridor() -> None:
    scene = Scene(boxes=(Box(1.5, 0.0, 0.4, 0.4, 0.4, (150, 60, 50)),), room=ROOM)
    f, _ = render(scene)
    ob = pipeline().process(f).obstacles  # type: ignore[arg-type]
    assert abs(ob.nearest_m - 1.3) < 0.05  # the box's front face
    assert abs(ob.nearest_bearing_rad) < 0.2
    centre = len(ob.sectors_free) // 2
    assert ob.sectors_free[centre] is True  # 1.3 m is beyond the 1.0 m sector range
    assert 0.7 < ob.valid_fraction < 1.0  # the floor right in front is nearer than 0.5 m: no reading


def test_wall_is_the_nearest_when_nothing_else() -> None:
    f, _ = render(Scene(room=ROOM))
    ob = pipeline().process(f).obstacles  # type: ignore[arg-type]
    assert abs(ob.nearest_m - 3.0) < 0.08
    assert all(ob.sectors_free)


def test_floor_is_not_an_obstacle_with_a_tilted_camera() -> None:
    tilt = math.radians(20)
    f, _ = render(Scene(room=RectRoom(-2.0, -8.0, 9.0, 8.0)), tilt)
    ob = pipeline(tilt).process(f).obstacles  # type: ignore[arg-type]
    assert ob.nearest_m == math.inf and all(ob.sectors_free)
    untilted = VisionPipeline(VisionSettings(method="scored"), CameraIntrinsics(), CameraMount(0.30, 0.10, 0.0))
    wrong = untilted.process(f).obstacles  # type: ignore[arg-type]
    assert wrong.nearest_m < 3.0  # without the tilt the floor looks like a ramp of obstacles


def test_sector_on_the_left_blocked() -> None:
    scene = Scene(boxes=(Box(0.9, 0.45, 0.3, 0.3, 0.5, (60, 120, 70)),), room=ROOM)
    f, _ = render(scene)
    ob = pipeline().process(f).obstacles  # type: ignore[arg-type]
    blocked = [b for b, free in zip(ob.sector_bearings_rad, ob.sectors_free) if not free]
    assert blocked and all(b > 0 for b in blocked)  # left = positive bearing
    assert ob.nearest_m > 2.5  # the corridor itself is clear up to the wall


def test_target_is_not_its_own_obstacle() -> None:
    ball = Sphere(1.0, 0.0, 0.12, 0.12, (235, 205, 30), is_target=True)
    f, _ = render(Scene(spheres=(ball,), room=ROOM))
    p = make_pipeline().process(f)  # type: ignore[arg-type]
    assert p.target.detected and abs(p.target.range_m - 0.9) < 0.03
    assert p.obstacles.nearest_m > 2.5


def test_no_depth_means_no_obstacle_information() -> None:
    import numpy as np

    f = frame(np.zeros((480, 640, 3), np.uint8))
    ob = make_pipeline().process(f).obstacles
    assert ob.valid_fraction == 0.0 and ob.nearest_m == math.inf


def test_lighting_does_not_change_obstacles() -> None:
    dim = Scene(boxes=(Box(1.5, 0.0, 0.4, 0.4, 0.4, (150, 60, 50)),), room=ROOM, lighting=Lighting(level=0.3))
    f, _ = render(dim)
    assert abs(pipeline().process(f).obstacles.nearest_m - 1.3) < 0.05  # type: ignore[arg-type]
