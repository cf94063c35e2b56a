"""The geometric sensor reports what the projection (and the renderer) say, and refuses what a
Kinect + vision could not see."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from qbotd.core.camera import CameraIntrinsics, CameraMount
from qbotd.core.geometry import Pose2D
from qbotd.world.kinect_sensor import KinectNoise
from qbotd.world.projection import project_world_sphere
from qbotd.world.raycast import LABEL_SPHERE
from qbotd.world.render import Renderer
from qbotd.world.scene import Box, CameraPose, CircularChamber, Cylinder, RectRoom, Scene, Sphere
from qbotd.world.sensor import GeometricSensor, SensorNoise

INTR = CameraIntrinsics()
MOUNT = CameraMount()
YELLOW = (235, 205, 30)


def _ball(x: float, y: float, z: float = 0.12) -> Sphere:
    return Sphere(x, y, z, 0.12, YELLOW, is_target=True)


def _ideal() -> GeometricSensor:
    return GeometricSensor(INTR, MOUNT, SensorNoise.ideal())


@pytest.mark.parametrize(
    ("pose", "ball"),
    [(Pose2D(), _ball(2.0, 0.0)), (Pose2D(), _ball(1.4, 0.5, 0.3)), (Pose2D(1.0, 2.0, -2.0), _ball(1.0 + 2.5 * math.cos(-2.2), 2.0 + 2.5 * math.sin(-2.2)))],
)
def test_observation_agrees_with_projection_and_renderer(pose: Pose2D, ball: Sphere) -> None:
    sensor = _ideal()
    camera = sensor.camera_pose(pose)
    obs = sensor.observe(Scene(spheres=(ball,)), camera, stamp_s=12.5)
    proj = project_world_sphere(INTR, camera, ball)
    assert obs.detected and proj is not None and obs.stamp_s == 12.5
    assert obs.u_px == pytest.approx(proj.u_px) and obs.v_px == pytest.approx(proj.v_px)
    assert obs.radius_px == pytest.approx(proj.radius_px, rel=1e-6)
    assert obs.range_m == pytest.approx(proj.range_m)
    assert obs.bearing_rad == pytest.approx(INTR.bearing_rad(obs.u_px))
    # robot-frame position: the blob centroid's ray corrected to the centre's projection, at the
    # true range, as vision does — exactly the ball's centre (the bare centroid ray is not)
    bx, by = pose.to_body(ball.x_m, ball.y_m)
    assert obs.x_m == pytest.approx(bx, abs=1e-6) and obs.y_m == pytest.approx(by, abs=1e-6)
    assert obs.confidence == pytest.approx(1.0)
    # and the renderer draws the ball where the sensor says it is
    _, _, labels = Renderer(INTR, KinectNoise.ideal()).render_labels(Scene(spheres=(ball,)), camera)
    vs, us = np.nonzero(labels == LABEL_SPHERE)
    assert abs(us.mean() - obs.u_px) < 1.0 and abs(vs.mean() - obs.v_px) < 1.0
    assert abs(math.sqrt(us.size / math.pi) - obs.radius_px) < 1.0


@pytest.mark.parametrize(
    ("scene", "reason"),
    [
        (Scene(spheres=(_ball(-2.0, 0.0),)), "behind"),
        (Scene(spheres=(_ball(1.0, 1.5),)), "field of view"),
        (Scene(spheres=(_ball(3.0, 0.0),), cylinders=(Cylinder(1.5, 0.0, 0.175, 0.45, (40, 40, 48)),)), "occluded by a cylinder"),
        (Scene(spheres=(_ball(3.0, 0.0),), boxes=(Box(1.5, 0.0, 0.5, 0.5, 0.5, (150, 90, 40)),)), "occluded by a box"),
        (Scene(spheres=(_ball(3.0, 0.0),), room=RectRoom(-1.0, -2.0, 2.0, 2.0)), "occluded by a wall"),
        (Scene(spheres=(_ball(3.0, 0.0),), chamber=CircularChamber(0.0, 0.0, 2.0)), "occluded by a wall"),
        (Scene(spheres=(Sphere(2.0, 0.0, 0.12, 0.12, YELLOW),)), "no target"),
    ],
)
def test_not_detected_when_vision_could_not_see_it(scene: Scene, reason: str) -> None:
    obs = _ideal().observe(scene, CameraPose(Pose2D()), 1.0)
    assert not obs.detected
    assert reason in obs.reason
    assert math.isnan(obs.u_px) and obs.stamp_s == 1.0


@pytest.mark.parametrize("ball", [_ball(0.55, 0.0, 0.3), _ball(4.6, 0.0)])  # surface 0.33 m / 4.38 m away
def test_outside_depth_range_detected_without_range(ball: Sphere) -> None:
    obs = _ideal().observe(Scene(spheres=(ball,)), CameraPose(Pose2D()), 0.0)
    proj = project_world_sphere(INTR, CameraPose(Pose2D()), ball)
    assert obs.detected and proj is not None
    assert math.isnan(obs.range_m) and math.isnan(obs.x_m) and math.isnan(obs.y_m)
    assert obs.u_px == pytest.approx(proj.u_px) and obs.radius_px == pytest.approx(proj.radius_px)
    assert obs.confidence == pytest.approx(0.7)


def test_tiny_target_not_detected() -> None:
    # at 3 m the ball covers ≈ 1490 px
    small = GeometricSensor(INTR, MOUNT, replace(SensorNoise.ideal(), min_area_px=2000.0))
    obs = small.observe(Scene(spheres=(_ball(3.0, 0.0),)), CameraPose(Pose2D()), 0.0)
    assert not obs.detected and "too small" in obs.reason


def test_partly_hidden_target_still_detected_with_lower_confidence() -> None:
    pole = Box(1.5, 0.035, 0.06, 0.06, 1.0, (0, 0, 0))
    obs = _ideal().observe(Scene(spheres=(_ball(3.0, 0.0),), boxes=(pole,)), CameraPose(Pose2D()), 0.0)
    assert obs.detected and obs.confidence < 0.95
    # the centroid moves to the visible (right, u > cx) side
    assert obs.u_px > INTR.cx_px


def test_noise_is_seeded_and_has_the_configured_size() -> None:
    noise = SensorNoise(centroid_sigma_px=0.5, radius_sigma_px=0.4, range_sigma_m=0.01, range_sigma_per_m2=0.0)
    scene = Scene(spheres=(_ball(2.0, 0.1),))
    camera = CameraPose(Pose2D())
    a = GeometricSensor(INTR, MOUNT, noise, seed=7)
    b = GeometricSensor(INTR, MOUNT, noise, seed=7)
    c = GeometricSensor(INTR, MOUNT, noise, seed=8)
    obs_a = [a.observe(scene, camera, 0.0) for _ in range(400)]
    obs_b = [b.observe(scene, camera, 0.0) for _ in range(400)]
    assert obs_a == obs_b
    assert obs_a[:5] != [c.observe(scene, camera, 0.0) for _ in range(5)]
    truth = _ideal().observe(scene, camera, 0.0)
    du = np.array([o.u_px - truth.u_px for o in obs_a])
    dr = np.array([o.range_m - truth.range_m for o in obs_a])
    assert 0.4 < du.std() < 0.6 and abs(du.mean()) < 0.08
    assert 0.008 < dr.std() < 0.012
    # range noise moves the position along the line of sight
    pos = np.array([math.hypot(o.x_m - truth.x_m, o.y_m - truth.y_m) for o in obs_a])
    assert 0.005 < float(np.median(pos)) < 0.02


def test_default_noise_grows_with_range() -> None:
    camera = CameraPose(Pose2D())

    def spread(d: float) -> float:
        s = GeometricSensor(INTR, MOUNT, seed=1)
        truth = _ideal().observe(Scene(spheres=(_ball(d, 0.0),)), camera, 0.0)
        return float(np.std([s.observe(Scene(spheres=(_ball(d, 0.0),)), camera, 0.0).range_m - truth.range_m for _ in range(300)]))

    assert spread(3.5) > 1.3 * spread(1.0)


def test_obstacle_report_nearest_in_corridor() -> None:
    sensor = _ideal()
    robot = Cylinder(2.0, 0.1, 0.175, 0.45, (40, 40, 48))
    camera = CameraPose(Pose2D())
    rep = sensor.obstacles(Scene(cylinders=(robot,), spheres=(_ball(1.2, 0.0),)), camera, 3.0)
    # the cylinder's front face in the corridor: x ≈ 2.0 − √(0.175² − y²) at the nearest ray
    assert 1.82 <= rep.nearest_m <= 1.86 and rep.stamp_s == 3.0
    assert len(rep.sectors_free) == len(rep.sector_bearings_rad) == 7
    assert all(rep.sectors_free)  # nothing within 1 m (the target ball is not an obstacle)
    # an obstacle off to the side: not in the corridor, but it blocks its sector when near
    side = Box(0.9, 0.6, 0.3, 0.3, 0.5, (150, 90, 40))
    rep = sensor.obstacles(Scene(boxes=(side,)), camera, 0.0)
    assert rep.nearest_m == math.inf
    blocked = [b for b, free in zip(rep.sector_bearings_rad, rep.sectors_free) if not free]
    assert blocked and all(b > 0 for b in blocked)  # on the left
    # a wall ahead inside the room
    rep = sensor.obstacles(Scene(room=RectRoom(-3.0, -3.0, 2.5, 3.0)), camera, 0.0)
    assert rep.nearest_m == pytest.approx(2.5, abs=1e-6)
    # too close for the Kinect: invisible, and the corridor reads as blind
    close = Box(0.5, 0.0, 0.2, 1.0, 0.6, (150, 90, 40))
    rep_close = sensor.obstacles(Scene(boxes=(close,), room=RectRoom(-3.0, -3.0, 2.5, 3.0)), camera, 0.0)
    assert rep_close.nearest_m == math.inf
    assert rep_close.valid_fraction < 0.5 * rep.valid_fraction
    # a low box below the field of view at short range is not seen either
    low = Box(0.75, 0.0, 0.1, 0.5, 0.03, (150, 90, 40))
    assert sensor.obstacles(Scene(boxes=(low,)), camera, 0.0).nearest_m == math.inf


def test_perceive_bundles_target_and_obstacles() -> None:
    sensor = GeometricSensor(INTR, MOUNT, seed=3)
    scene = Scene(spheres=(_ball(2.0, 0.0),), room=RectRoom(-3, -3, 3.5, 3))
    p1 = sensor.perceive(scene, sensor.camera_pose(Pose2D()), 0.5)
    p2 = sensor.perceive(scene, sensor.camera_pose(Pose2D()), 0.6)
    assert p1.target.detected and p1.obstacles.nearest_m == pytest.approx(3.5, abs=0.05)
    assert p2.frame_seq == p1.frame_seq + 1


def test_noise_validation() -> None:
    with pytest.raises(ValueError, match="centroid_sigma_px"):
        SensorNoise(centroid_sigma_px=-1)
    with pytest.raises(ValueError, match="miss_probability"):
        SensorNoise(miss_probability=2)


def test_bad_camera_is_an_error_not_a_free_corridor() -> None:
    sensor = _ideal()
    scene = Scene(spheres=(_ball(2.0, 0.0),), room=RectRoom(-3, -3, 3, 3))
    with pytest.raises(ValueError, match="finite"):
        sensor.observe(scene, CameraPose(Pose2D(math.nan, 0.0, 0.0)), 0.0)
    with pytest.raises(ValueError, match="finite"):
        sensor.obstacles(scene, CameraPose(Pose2D(0.0, math.inf, 0.0)), 0.0)
    # a ball with a NaN coordinate is simply not seen
    broken = Scene(spheres=(Sphere(math.nan, 0.0, 0.12, 0.12, YELLOW, True),))
    assert not sensor.observe(broken, CameraPose(Pose2D()), 0.0).detected


def test_obstacle_culling_keeps_what_the_rays_can_hit() -> None:
    # many robots around: the culled ray cast must equal casting against each robot alone
    robots = tuple(Cylinder(2.0 * math.cos(a), 2.0 * math.sin(a), 0.175, 0.45, (40, 40, 48)) for a in np.linspace(-1.2, 1.2, 13))
    camera = CameraPose(Pose2D(0.0, 0.0, 0.1))
    sensor = _ideal()
    together = sensor.obstacles(Scene(cylinders=robots), camera, 0.0)
    nearest = min(sensor.obstacles(Scene(cylinders=(r,)), camera, 0.0).nearest_m for r in robots)
    assert together.nearest_m == pytest.approx(nearest)
    blocked_any = [any(not sensor.obstacles(Scene(cylinders=(r,)), camera, 0.0).sectors_free[i] for r in robots) for i in range(7)]
    assert [not f for f in together.sectors_free] == blocked_any
    # a robot just outside the field of view's edge is still hit by the widest ray
    edge = math.atan(319.5 / 525.0)
    beside = Cylinder(0.1 + 0.8 * math.cos(edge + 0.15), 0.8 * math.sin(edge + 0.15), 0.175, 0.45, (40, 40, 48))
    near = Scene(cylinders=(beside,))
    assert not all(sensor.obstacles(near, CameraPose(Pose2D()), 0.0).sectors_free)
