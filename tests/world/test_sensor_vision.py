"""The geometric sensor stands in for rendering + vision in large sims, so it must report what
the real vision pipeline reports on rendered frames of the same scene: same detect / no-detect
decisions, same "no depth" cases, and errors of the same size."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qbotd.core.camera import CameraIntrinsics, CameraMount
from qbotd.core.geometry import Pose2D
from qbotd.core.observation import TargetObservation
from qbotd.core.robot import RgbdFrame
from qbotd.perception.pipeline import VisionPipeline
from qbotd.perception.settings import VisionSettings
from qbotd.world.kinect_sensor import KinectNoise
from qbotd.world.render import Renderer
from qbotd.world.scene import Box, CameraPose, Cylinder, RectRoom, Scene, Sphere
from qbotd.world.sensor import GeometricSensor, SensorNoise

INTR = CameraIntrinsics()
MOUNT = CameraMount()
YELLOW = (235, 205, 30)
ROOM = RectRoom(-2.0, -4.0, 6.0, 4.0)
CAMERA = CameraPose(Pose2D())
RIGHT_EDGE_Y = -1.9 * 320.0 / 525.0  # a ball 2 m ahead centred on the right image edge


def _scene(ball: Sphere, **extra: object) -> Scene:
    return Scene(spheres=(ball,), room=ROOM, **extra)  # type: ignore[arg-type]


def _ball(x: float, y: float, z: float = 0.12) -> Sphere:
    return Sphere(x, y, z, 0.12, YELLOW, is_target=True)


CASES = {
    "clear": _scene(_ball(2.1, 0.2)),
    "beyond depth range": _scene(_ball(4.6, 0.0)),
    "too close for depth": _scene(_ball(0.55, 0.0, 0.3)),
    "hidden by a robot": _scene(_ball(3.0, 0.0), cylinders=(Cylinder(1.5, 0.0, 0.175, 0.45, (40, 40, 48)),)),
    "half behind a robot": _scene(_ball(3.0, 0.0), cylinders=(Cylinder(1.5, 0.2, 0.175, 0.45, (40, 40, 48)),)),
    "behind a pole": _scene(_ball(3.0, 0.0), boxes=(Box(1.5, 0.035, 0.06, 0.06, 1.0, (0, 0, 0)),)),
    "mostly in view at the edge": _scene(_ball(2.0, RIGHT_EDGE_Y + 0.06, 0.3)),
    "out of view": _scene(_ball(1.0, 1.5)),
}


def _vision(scene: Scene) -> TargetObservation:
    rgb, depth = Renderer(INTR, KinectNoise.realistic(), seed=11).render(scene, CAMERA)
    return VisionPipeline(VisionSettings(), INTR, MOUNT).process(RgbdFrame(rgb, depth, 0.0, 0, INTR)).target


@pytest.mark.parametrize("name", list(CASES))
def test_sensor_decides_like_vision_on_rendered_frames(name: str) -> None:
    scene = CASES[name]
    seen = _vision(scene)
    model = GeometricSensor(INTR, MOUNT, seed=1).observe(scene, CAMERA, 0.0)
    assert model.detected == seen.detected, (seen.reason, model.reason)
    if not seen.detected:
        return
    assert math.isnan(model.range_m) == math.isnan(seen.range_m)
    assert abs(model.u_px - seen.u_px) < 2.5 and abs(model.v_px - seen.v_px) < 2.5
    assert abs(model.radius_px - seen.radius_px) < 0.1 * seen.radius_px + 1.0
    assert abs(model.confidence - seen.confidence) < 0.25
    if not math.isnan(seen.range_m):
        assert abs(model.range_m - seen.range_m) < 0.02 * seen.range_m
        assert math.hypot(model.x_m - seen.x_m, model.y_m - seen.y_m) < 0.03


def test_sensor_noise_is_the_size_of_vision_errors() -> None:
    """At 1–3.5 m: vision's error on rendered frames vs the model's default noise (RMS)."""
    truth_sensor = GeometricSensor(INTR, MOUNT, SensorNoise.ideal())
    model = GeometricSensor(INTR, MOUNT, seed=2)
    renderer = Renderer(INTR, KinectNoise.realistic(), seed=5)
    vision = VisionPipeline(VisionSettings(), INTR, MOUNT)
    rng = np.random.default_rng(3)
    vis_err: list[tuple[float, float, float]] = []
    mod_err: list[tuple[float, float, float]] = []
    for i in range(10):
        d, b = rng.uniform(1.0, 3.5), rng.uniform(-0.3, 0.3)
        scene = _scene(_ball(0.1 + d * math.cos(b), d * math.sin(b)))
        truth = truth_sensor.observe(scene, CAMERA, 0.0)
        rgb, depth = renderer.render(scene, CAMERA)
        seen = vision.process(RgbdFrame(rgb, depth, 0.0, i, INTR)).target
        assert seen.detected and truth.detected
        vis_err.append((seen.u_px - truth.u_px, seen.radius_px - truth.radius_px, seen.range_m - truth.range_m))
        for _ in range(5):
            o = model.observe(scene, CAMERA, 0.0)
            mod_err.append((o.u_px - truth.u_px, o.radius_px - truth.radius_px, o.range_m - truth.range_m))
    rms_vis = np.sqrt(np.mean(np.square(vis_err), axis=0))
    rms_mod = np.sqrt(np.mean(np.square(mod_err), axis=0))
    floors = np.array([0.05, 0.2, 0.002])  # below these, both are "exact"
    ratio = np.maximum(rms_mod, floors) / np.maximum(rms_vis, floors)
    assert np.all((ratio > 1 / 3) & (ratio < 3)), (rms_vis, rms_mod)


OBSTACLE_ROOM = RectRoom(-2.0, -3.0, 3.0, 3.0)
OBSTACLE_CASES = {
    "empty room": Scene(room=OBSTACLE_ROOM),
    "robot ahead": Scene(cylinders=(Cylinder(1.5, 0.1, 0.175, 0.45, (40, 40, 48)),), room=OBSTACLE_ROOM),
    "robot near": Scene(cylinders=(Cylinder(0.9, -0.1, 0.175, 0.45, (40, 40, 48)),), room=OBSTACLE_ROOM),
    "box to the left": Scene(boxes=(Box(0.9, 0.6, 0.3, 0.3, 0.5, (150, 90, 40)),), room=OBSTACLE_ROOM),
    "box too close to see": Scene(boxes=(Box(0.5, 0.0, 0.2, 1.0, 0.6, (150, 90, 40)),), room=OBSTACLE_ROOM),
    "target is no obstacle": Scene(spheres=(_ball(1.5, 0.0),), room=OBSTACLE_ROOM),
}


@pytest.mark.parametrize("tilt", [0.0, 0.2])
@pytest.mark.parametrize("name", list(OBSTACLE_CASES))
def test_obstacle_model_reports_like_the_depth_detector(name: str, tilt: float) -> None:
    scene = OBSTACLE_CASES[name]
    mount = CameraMount(tilt_rad=tilt)
    camera = CameraPose(Pose2D(), tilt_rad=tilt)
    rgb, depth = Renderer(INTR, KinectNoise.realistic(), seed=2).render(scene, camera)
    seen = VisionPipeline(VisionSettings(), INTR, mount).process(RgbdFrame(rgb, depth, 0.0, 0, INTR)).obstacles
    model = GeometricSensor(INTR, mount, seed=2).obstacles(scene, camera, 0.0)
    assert model.sector_bearings_rad == pytest.approx(seen.sector_bearings_rad)
    assert model.sectors_free == seen.sectors_free
    if math.isinf(seen.nearest_m):
        assert math.isinf(model.nearest_m)
    else:
        assert abs(model.nearest_m - seen.nearest_m) < 0.05
    assert abs(model.valid_fraction - seen.valid_fraction) < 0.15
