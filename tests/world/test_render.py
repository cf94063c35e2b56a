"""The synthetic Kinect renders what the pinhole model says, with the Kinect's depth behaviour.

Ground truth comes from ``qbotd.world.projection`` (closed-form ellipse of a sphere) and from the
label image, never from the renderer's own internals.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from qbotd.core.camera import CameraIntrinsics
from qbotd.core.geometry import Pose2D
from qbotd.world.kinect_sensor import DEPTH_MODELS, DepthModel, KinectNoise
from qbotd.world.projection import project_world_sphere, world_to_optical
from qbotd.world.raycast import LABEL_BOX, LABEL_CYLINDER, LABEL_SPHERE, LABEL_WALL
from qbotd.world.render import Renderer
from qbotd.world.scene import Box, CameraPose, CircularChamber, Cylinder, Lighting, RectRoom, Scene, Sphere

INTR = CameraIntrinsics()
YELLOW = (230, 200, 20)
R = 0.12


def _ball(x: float, y: float, z: float = R) -> Sphere:
    return Sphere(x, y, z, R, YELLOW, is_target=True)


# (robot pose, tilt, ball) — on-axis, off-axis, near each image edge but fully visible, tilted.
SPHERE_CASES = [
    (Pose2D(0, 0, 0), 0.0, _ball(2.0, 0.0, 0.30)),
    (Pose2D(0, 0, 0), 0.0, _ball(1.5, 0.5, 0.20)),
    (Pose2D(1.0, -2.0, 0.7), 0.0, _ball(1.0 + 3.0 * math.cos(0.7) - 1.0 * math.sin(0.7), -2.0 + 3.0 * math.sin(0.7) + 1.0 * math.cos(0.7))),
    (Pose2D(0, 0, 0), 0.0, _ball(1.6, -0.62, 0.30)),  # right edge
    (Pose2D(0, 0, 0), 0.0, _ball(1.3, 0.2, 0.70)),  # top edge
    (Pose2D(0, 0, math.pi), 0.25, _ball(-0.9, -0.2, 0.10)),  # camera pitched down, close
]


@pytest.mark.parametrize(("pose", "tilt", "ball"), SPHERE_CASES)
def test_sphere_matches_pinhole_projection(pose: Pose2D, tilt: float, ball: Sphere) -> None:
    camera = CameraPose(pose, tilt_rad=tilt)
    proj = project_world_sphere(INTR, camera, ball)
    assert proj is not None
    # fully inside the image, with margin, so the whole ellipse is rendered
    assert proj.semi_major_px + 2 < proj.u_px < INTR.width_px - proj.semi_major_px - 2 or proj.u_px == 319.5
    rgb, depth, labels = Renderer(INTR, KinectNoise.ideal()).render_labels(Scene(spheres=(ball,)), camera)
    mask = labels == LABEL_SPHERE
    vs, us = np.nonzero(mask)
    assert abs(us.mean() - proj.u_px) < 1.0
    assert abs(vs.mean() - proj.v_px) < 1.0
    assert abs(math.sqrt(mask.sum() / math.pi) - proj.radius_px) < 1.0
    # Depth 1: the pixel through the sphere's centre shows its nearest point, z = (D − r)·z_c/D.
    centre_mm = float(depth[round(proj.center_v_px), round(proj.center_u_px)])
    assert abs(centre_mm - 1000 * proj.surface_z_m) <= 0.01 * 1000 * proj.surface_z_m
    # Depth 2: the median over the blob vs z_c − r/√2 (median depth of a sphere's visible cap seen
    # from afar; perspective shifts it by (r/D)², well inside 1 % beyond 1 m).
    if proj.range_m > 1.0:
        median_mm = float(np.median(depth[mask]))
        expected = 1000 * (proj.depth_m - R / math.sqrt(2))
        assert abs(median_mm - expected) <= 0.01 * expected
    # colour: yellow hue everywhere on the ball, brightness varies (shading)
    pix = rgb[mask].astype(float)
    assert (pix[:, 0] > pix[:, 2] + 60).all() and (pix[:, 1] > pix[:, 2] + 40).all()
    assert pix[:, 0].max() - pix[:, 0].min() > 40


def test_frame_contract() -> None:
    rgb, depth = Renderer(INTR).render(Scene(spheres=(_ball(2, 0),), room=RectRoom(-3, -3, 3, 3)), CameraPose(Pose2D()))
    assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8 and rgb.flags.c_contiguous
    assert depth.shape == (480, 640) and depth.dtype == np.uint16 and depth.flags.c_contiguous
    # small intrinsics work too (shape follows the intrinsics)
    small = CameraIntrinsics(160, 120, 131.25, 131.25, 79.5, 59.5)
    rgb, depth = Renderer(small).render(Scene(spheres=(_ball(2, 0),)), CameraPose(Pose2D()))
    assert rgb.shape == (120, 160, 3) and depth.shape == (120, 160)


def test_returned_arrays_are_fresh() -> None:
    renderer = Renderer(INTR, KinectNoise.ideal())
    scene = Scene(spheres=(_ball(2, 0),))
    rgb1, depth1 = renderer.render(scene, CameraPose(Pose2D()))
    keep_rgb, keep_depth = rgb1.copy(), depth1.copy()
    rgb1[:] = 0
    depth1[:] = 0
    rgb2, depth2 = renderer.render(scene, CameraPose(Pose2D()))
    assert np.array_equal(rgb2, keep_rgb) and np.array_equal(depth2, keep_depth)
    assert not np.shares_memory(rgb1, rgb2) and not np.shares_memory(depth1, depth2)


@pytest.mark.parametrize(("distance_m", "expect_reading"), [(0.40, False), (0.62, True), (3.7, True), (4.5, False)])
def test_kinect_range_limits(distance_m: float, expect_reading: bool) -> None:
    # a wall straight ahead at distance_m (the camera sits 0.10 m ahead of the robot origin)
    room = RectRoom(-5.0, -5.0, 0.10 + distance_m, 5.0, height_m=2.0)
    depth = Renderer(INTR, KinectNoise.ideal()).render(Scene(room=room), CameraPose(Pose2D()))[1]
    centre = depth[150:235, 280:360]  # above the floor
    if expect_reading:
        assert np.all(np.abs(centre.astype(int) - round(1000 * distance_m)) <= 1)
    else:
        assert np.all(centre == 0)


def test_box_and_wall_depth() -> None:
    # an axis-aligned box face-on at x = 2.0 (its near face), a wall at x = 3.5; camera at x = 0.1
    box = Box(2.2, 0.0, 0.4, 0.6, 0.5, (150, 90, 40))
    room = RectRoom(-1.0, -3.0, 3.6, 3.0, height_m=1.5)
    camera = CameraPose(Pose2D())
    renderer = Renderer(INTR, KinectNoise.ideal())
    _, depth, labels = renderer.render_labels(Scene(boxes=(box,), room=room), camera)
    on_box = labels == LABEL_BOX
    assert on_box.sum() > 1000
    assert np.all(np.abs(depth[on_box].astype(int) - 1900) <= 1)  # z of the face plane, every pixel
    on_wall = labels == LABEL_WALL
    straight = on_wall[:, 300:340] & (depth[:, 300:340] > 0)
    assert np.all(np.abs(depth[:, 300:340][straight].astype(int) - 3500) <= 1)
    # a yawed wall point: the side wall y = 3.0 seen 45° left, z = 3.0 / tan(45°) ... check with projection
    u = 0
    x_n = (u - INTR.cx_px) / INTR.fx_px  # ray (x_n, y_n, 1): left component −x_n hits y = 3 at z = 3/−x_n
    z_side = 3.0 / -x_n
    col = depth[239, 0]
    if z_side < 4.0:
        assert abs(int(col) - 1000 * z_side) <= 2


def test_cylinder_in_front_hides_sphere() -> None:
    ball = _ball(3.0, 0.0)
    robot = Cylinder(1.5, 0.0, 0.175, 0.45, (40, 40, 48), name="qbot2")
    renderer = Renderer(INTR, KinectNoise.ideal())
    _, _, seen = renderer.render_labels(Scene(spheres=(ball,)), CameraPose(Pose2D()))
    assert (seen == LABEL_SPHERE).sum() > 500
    _, depth, hidden = renderer.render_labels(Scene(spheres=(ball,), cylinders=(robot,)), CameraPose(Pose2D()))
    assert (hidden == LABEL_SPHERE).sum() == 0
    cyl = hidden == LABEL_CYLINDER
    # the cylinder's front at the centre column is 1.5 − 0.175 − 0.1 ahead of the camera
    assert abs(int(depth[260, 320]) - 1225) <= 1 and cyl[260, 320]
    # and removing it by name brings the ball back
    _, _, again = renderer.render_labels(Scene(spheres=(ball,), cylinders=(robot,)).without("qbot2"), CameraPose(Pose2D()))
    assert np.array_equal(again == LABEL_SPHERE, seen == LABEL_SPHERE)


def test_cylinder_top_visible_from_above() -> None:
    # a low cylinder below the camera shows its top cap: depth along the centre row is continuous
    low = Cylinder(1.2, 0.0, 0.175, 0.15, (40, 40, 48))
    camera = CameraPose(Pose2D(), tilt_rad=0.3)
    _, depth, labels = Renderer(INTR, KinectNoise.ideal()).render_labels(Scene(cylinders=(low,)), camera)
    col = labels[:, 320] == LABEL_CYLINDER
    rows = np.nonzero(col)[0]
    assert rows.size > 20
    # the top cap's top pixel is its far rim: the plane z = 0.15 at horizontal distance 1.2+0.175−0.1
    v = rows.min()
    c, s = math.cos(0.3), math.sin(0.3)
    x_opt, y_opt, z_opt = world_to_optical(camera, 1.2 + 0.175, 0.0, 0.15)
    assert abs(v - (INTR.fy_px * y_opt / z_opt + INTR.cy_px)) <= 1.5
    del c, s


def test_same_seed_same_frames_different_seed_differs() -> None:
    scene = Scene(spheres=(_ball(1.5, 0.2),), cylinders=(Cylinder(2.5, -0.5, 0.175, 0.45, (40, 40, 48)),), room=RectRoom(-3, -3, 3.5, 3))
    camera = CameraPose(Pose2D())
    a, b, c = Renderer(INTR, seed=3), Renderer(INTR, seed=3), Renderer(INTR, seed=4)
    for _ in range(2):
        ra, da = a.render(scene, camera)
        rb, db = b.render(scene, camera)
        rc, dc = c.render(scene, camera)
        assert np.array_equal(ra, rb) and np.array_equal(da, db)
        assert not np.array_equal(ra, rc) and not np.array_equal(da, dc)


def test_depth_noise_grows_with_distance_and_is_quantised() -> None:
    renderer = Renderer(INTR, KinectNoise(depth_sigma_mm_per_m2=2.5, projector_shadow=False, edge_holes=False, rgb_sigma=0.0), seed=1)
    stds = []
    for d in (1.0, 2.0, 3.5):
        room = RectRoom(-5.0, -5.0, 0.10 + d, 5.0, height_m=2.0)
        depth = renderer.render(Scene(room=room), CameraPose(Pose2D()))[1]
        patch = depth[140:235, 260:380].astype(float)
        assert abs(patch.mean() - 1000 * d) < 3 * 2.5 * d * d / 10 + 0.5  # unbiased
        stds.append(patch.std())
    for d, sd in zip((1.0, 2.0, 3.5), stds):
        assert 0.7 * 2.5 * d * d < sd < 1.3 * 2.5 * d * d + 0.4  # σ = 2.5 mm·z², plus 1 mm quantisation
    assert stds[0] < stds[1] < stds[2]


def test_disparity_model_steps_grow_with_distance() -> None:
    renderer = Renderer(INTR, KinectNoise(depth_model="disparity", projector_shadow=False, edge_holes=False), seed=2)
    steps = []
    for d in (1.0, 3.5):
        room = RectRoom(-5.0, -5.0, 0.10 + d, 5.0, height_m=2.0)
        depth = renderer.render(Scene(room=room), CameraPose(Pose2D()))[1]
        values = np.unique(depth[140:235, 260:380])
        steps.append(float(np.median(np.diff(values))))
    # Kinect disparity steps: ≈ 3 mm at 1 m, ≈ 37 mm at 3.5 m
    assert steps[0] <= 4 and 25 <= steps[1] <= 50


def test_projector_shadow_left_of_objects_and_edge_holes() -> None:
    pole = Box(1.5, 0.0, 0.1, 0.1, 2.0, (150, 90, 40))
    room = RectRoom(-1.0, -3.0, 3.1, 3.0, height_m=2.0)
    camera = CameraPose(Pose2D())
    clean = Renderer(INTR, KinectNoise.ideal()).render(Scene(boxes=(pole,), room=room), camera)[1]
    holes = Renderer(INTR, KinectNoise.ideal().with_(projector_shadow=True)).render(Scene(boxes=(pole,), room=room), camera)[1]
    row = 150  # above the floor, pole in front of the wall at 3.0 m
    pole_cols = np.nonzero(np.abs(clean[row].astype(int) - 1350) <= 2)[0]
    left = pole_cols.min()
    # expected band: f·b·(1/z_pole − 1/z_wall) = 525·0.075·(1/1.35 − 1/3.0) ≈ 16 px
    band = 525 * 0.075 * (1 / 1.35 - 1 / 3.0)
    gone = np.nonzero((holes[row] == 0) & (clean[row] > 0))[0]
    assert gone.size > 0
    assert abs(gone.size - band) <= 2 and gone.max() < left and gone.min() >= left - band - 2
    # edge holes: only at silhouettes, with about the configured probability
    edgy = Renderer(INTR, KinectNoise.ideal().with_(edge_holes=True, edge_hole_probability=0.5), seed=5)
    d = edgy.render(Scene(boxes=(pole,), room=room), camera)[1]
    lost = (d == 0) & (clean > 0)
    assert lost.any()
    cols = np.nonzero(lost.any(axis=0))[0]
    assert set(cols.tolist()) <= set(range(pole_cols.min() - 1, pole_cols.max() + 2))


def test_lighting_level_scales_pixels() -> None:
    scene = Scene(spheres=(_ball(2.0, 0.0),), room=RectRoom(-3, -3, 3.5, 3))
    renderer = Renderer(INTR, KinectNoise.ideal())
    base = renderer.render(scene, CameraPose(Pose2D()))[0].astype(float)
    dim_scene = Scene(spheres=scene.spheres, room=scene.room, lighting=Lighting(level=0.5))
    dim = renderer.render(dim_scene, CameraPose(Pose2D()))[0].astype(float)
    unsaturated = base.max(axis=2) < 250
    ratio = dim[unsaturated].sum() / base[unsaturated].sum()
    assert 0.47 < ratio < 0.53


def test_motion_blur_only_when_turning() -> None:
    scene = Scene(spheres=(_ball(2.0, 0.0),), room=RectRoom(-3, -3, 3.5, 3))
    camera = CameraPose(Pose2D())
    sharp = Renderer(INTR, KinectNoise.ideal()).render(scene, camera)[0]
    blur_noise = KinectNoise.ideal().with_(motion_blur=True)
    still = Renderer(INTR, blur_noise).render(scene, camera, yaw_rate_radps=0.0)[0]
    turning = Renderer(INTR, blur_noise).render(scene, camera, yaw_rate_radps=2.0)[0]
    assert np.array_equal(sharp, still)
    # a horizontal blur of ≈ 2·0.02·525 = 21 px spreads edges: squared horizontal gradients drop
    def grad2(img: np.ndarray) -> float:
        return float((np.diff(img.astype(float), axis=1) ** 2).sum())

    assert grad2(turning) < 0.3 * grad2(sharp)
    # vertical edges are not blurred by a yaw-rate blur: rows stay as sharp
    def vgrad2(img: np.ndarray) -> float:
        return float((np.diff(img.astype(float), axis=0) ** 2).sum())

    assert vgrad2(turning) > 0.5 * vgrad2(sharp)


def test_sphere_position_follows_robot_pose() -> None:
    # the same relative geometry from another pose and heading gives the same image geometry
    # (shading differs: the light is fixed in the world, not to the robot)
    ball_rel = (2.0, 0.3)
    pose = Pose2D(1.5, -0.7, 2.1)
    bx, by = pose.to_world(*ball_rel)
    _, da, la = Renderer(INTR, KinectNoise.ideal()).render_labels(Scene(spheres=(_ball(*ball_rel),)), CameraPose(Pose2D()))
    _, db, lb = Renderer(INTR, KinectNoise.ideal()).render_labels(Scene(spheres=(_ball(bx, by),)), CameraPose(pose))
    assert np.abs(da.astype(int) - db.astype(int)).max() <= 1
    assert (la != lb).sum() <= 2


def test_noise_validation() -> None:
    with pytest.raises(ValueError, match="min_range_m"):
        KinectNoise(min_range_m=5.0)
    with pytest.raises(ValueError, match="edge_hole_probability"):
        KinectNoise(edge_hole_probability=1.5)
    with pytest.raises(ValueError, match="rgb_sigma"):
        KinectNoise(rgb_sigma=-1.0)
    with pytest.raises(ValueError, match="depth_model must be one of"):
        KinectNoise(depth_model="gaussian")  # type: ignore[arg-type]


def _expected_wall_depth(camera: CameraPose, scene: Scene, u: float, v: float) -> float:
    """Independent ray cast of one pixel against floor, room walls and chamber: optical z (m)."""
    from qbotd.world.projection import camera_origin_world, optical_to_world, pixel_ray

    o = camera_origin_world(camera)
    p = optical_to_world(camera, *pixel_ray(INTR, u, v))
    d = [p[i] - o[i] for i in range(3)]  # world direction with optical z = 1, so t = depth
    best = math.inf
    if d[2] < 0:
        best = o[2] / -d[2]
    if scene.room is not None:
        r = scene.room
        for axis, value in ((0, r.min_x_m), (0, r.max_x_m), (1, r.min_y_m), (1, r.max_y_m)):
            if abs(d[axis]) > 1e-12:
                t = (value - o[axis]) / d[axis]
                if 0 < t < best and 0 <= o[2] + t * d[2] <= r.height_m:
                    best = t
    if scene.chamber is not None:
        ch = scene.chamber
        px, py = o[0] - ch.x_m, o[1] - ch.y_m
        a = d[0] ** 2 + d[1] ** 2
        b = px * d[0] + py * d[1]
        c = px * px + py * py - ch.radius_m**2
        t = (-b + math.sqrt(b * b - a * c)) / a
        if 0 < t < best and 0 <= o[2] + t * d[2] <= ch.height_m:
            best = t
    return best


@pytest.mark.parametrize("tilt", [0.0, 0.2, -0.1])
@pytest.mark.parametrize(
    "scene",
    [
        Scene(room=RectRoom(-2.0, -1.5, 3.0, 2.5, height_m=0.8)),
        Scene(chamber=CircularChamber(0.3, -0.2, 2.2, height_m=0.6)),
        Scene(room=RectRoom(-2.0, -1.5, 3.0, 2.5, height_m=0.8), chamber=CircularChamber(0.3, -0.2, 2.6, height_m=0.5)),
    ],
)
def test_floor_and_walls_match_an_independent_ray_cast(tilt: float, scene: Scene) -> None:
    camera = CameraPose(Pose2D(0.4, 0.3, 2.5), tilt_rad=tilt)
    renderer = Renderer(INTR, KinectNoise.ideal())
    z = renderer.depth_m(scene, camera)
    _, depth, labels = renderer.render_labels(scene, camera)
    rng = np.random.default_rng(1)
    for u, v in zip(rng.integers(0, 640, 60), rng.integers(0, 480, 60)):
        expected = _expected_wall_depth(camera, scene, float(u), float(v))
        if math.isinf(expected):
            assert math.isinf(z[v, u]) and depth[v, u] == 0
            continue
        assert abs(z[v, u] - expected) < 1e-4 * expected + 1e-5
        if 0.5 <= expected <= 4.0:
            assert abs(int(depth[v, u]) - 1000 * expected) <= 0.5 + 1e-3
    assert (labels == LABEL_WALL).sum() > 1000


def test_floor_tiles_are_fixed_in_the_world() -> None:
    from qbotd.world.projection import camera_origin_world, optical_to_world, pixel_ray

    scene = Scene()
    plain = Renderer(INTR, KinectNoise.ideal()).render(scene, CameraPose(Pose2D()))[0]
    light, dark = plain[470, 320].astype(int), None
    for pose in (Pose2D(0.0, 0.0, 0.0), Pose2D(1.3, -0.4, 2.0)):
        camera = CameraPose(pose, tilt_rad=0.15)
        rgb = Renderer(INTR, KinectNoise.ideal(), floor_tile_m=0.5).render(scene, camera)[0]
        o = camera_origin_world(camera)
        rng = np.random.default_rng(4)
        for u, v in zip(rng.integers(0, 640, 40), rng.integers(300, 480, 40)):
            p = optical_to_world(camera, *pixel_ray(INTR, float(u), float(v)))
            t = o[2] / (o[2] - p[2])  # ray hits z = 0
            x, y = o[0] + t * (p[0] - o[0]), o[1] + t * (p[1] - o[1])
            fx, fy = x / 0.5 - math.floor(x / 0.5), y / 0.5 - math.floor(y / 0.5)
            if min(fx, 1 - fx, fy, 1 - fy) < 0.02:
                continue  # too close to a tile edge to call
            odd = (math.floor(x / 0.5) + math.floor(y / 0.5)) % 2 == 1
            pix = rgb[v, u].astype(int)
            if odd:
                dark = pix if dark is None else dark
                assert np.array_equal(pix, dark) and np.all(pix < light)
            else:
                assert np.array_equal(pix, light)
    assert dark is not None and np.all(np.abs(dark - 0.92 * light) <= 1)
    with pytest.raises(ValueError, match="floor_tile_m"):
        Renderer(INTR, floor_tile_m=-1.0)


def test_bad_camera_is_a_clear_error_and_bad_objects_are_skipped() -> None:
    renderer = Renderer(INTR, KinectNoise.ideal())
    with pytest.raises(ValueError, match="camera pose must be finite"):
        renderer.render(Scene(), CameraPose(Pose2D(math.nan, 0.0, 0.0)))
    with pytest.raises(ValueError, match="tilt"):
        renderer.render(Scene(), CameraPose(Pose2D(), tilt_rad=2.0))
    broken = Sphere(math.nan, 0.0, 0.12, 0.12, YELLOW, is_target=True)
    good = _ball(2.0, 0.0)
    _, depth, labels = renderer.render_labels(Scene(spheres=(broken, good)), CameraPose(Pose2D()))
    assert (labels == LABEL_SPHERE).sum() == 0 and (labels == LABEL_SPHERE + 1).sum() > 500
    assert depth.dtype == np.uint16


@pytest.mark.parametrize("model", DEPTH_MODELS)
def test_no_surface_is_no_reading_under_every_noise_model(model: DepthModel) -> None:
    # looking over a low wall into the void: sky pixels must read 0, never 65535 or garbage
    scene = Scene(room=RectRoom(-3.0, -3.0, 3.0, 3.0, height_m=0.4))
    for seed in range(3):
        depth = Renderer(INTR, KinectNoise(depth_model=model), seed=seed).render(scene, CameraPose(Pose2D()))[1]
        assert np.all(depth[:100] == 0)
        assert depth.max() <= 4000 and depth[depth > 0].min() >= 500
