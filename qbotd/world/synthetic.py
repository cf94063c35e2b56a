"""Deterministic synthetic RGB-D frames with exact ground truth, from the fake world's renderer.

Used by the vision benchmark and the synthetic-accuracy tests: a yellow target sphere (the
scenarios' colour, 0.24 m) at a chosen range and bearing in a room, optionally with distractors —
a red and a blue ball, another robot (a dark cylinder), a box, and a yellow *poster* (a flat box on
the wall, the target's own colour but not round).  Ground truth comes from
``qbotd.world.projection`` (blob centroid of the sphere's exact image, range to its centre).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from qbotd.core.camera import CameraIntrinsics
from qbotd.core.geometry import Pose2D
from qbotd.core.observation import TargetObservation
from qbotd.world.kinect_sensor import KinectNoise
from qbotd.world.projection import SphereVisibility, sphere_visibility
from qbotd.world.raycast import LABEL_SPHERE
from qbotd.world.render import Renderer
from qbotd.world.scene import Box, CameraPose, Cylinder, Lighting, RectRoom, Scene, Sphere

TARGET_RGB = (235, 205, 30)
TARGET_RADIUS_M = 0.12
LIGHT_LEVELS = (0.55, 1.0, 1.3)
"""Dim, the lab's usual, bright: the levels of ``config/scenarios/clutter.toml``."""


@dataclass(frozen=True, slots=True)
class SyntheticFrame:
    rgb: npt.NDArray[np.uint8]
    depth_mm: npt.NDArray[np.uint16]
    truth: SphereVisibility
    """``truth.projection`` is the exact image; ``truth.visible_fraction`` how much is unhidden."""
    visible_u_px: float
    visible_v_px: float
    visible_area_px: int
    """Centroid and area of the target's rendered pixels (the renderer's label image): what a
    perfect detector reports, also when the ball is partly hidden or cut by the image border."""
    range_m: float
    bearing_rad: float
    light_level: float


def target_scene(range_m: float, bearing_rad: float, light_level: float, distractors: bool) -> Scene:
    """A 10 m × 8 m room, camera robot at the origin facing +x, target at (range, bearing) from the
    camera (range measured to the sphere's centre, bearing REP-103)."""
    cam_x = 0.10
    tx = cam_x + range_m * math.cos(bearing_rad)
    ty = range_m * math.sin(bearing_rad)
    spheres = [Sphere(tx, ty, TARGET_RADIUS_M, TARGET_RADIUS_M, TARGET_RGB, is_target=True)]
    cylinders: list[Cylinder] = []
    boxes: list[Box] = []
    if distractors:
        side = -1.0 if ty >= 0 else 1.0
        spheres.append(Sphere(tx * 0.8 + 0.3, ty + side * 0.7, TARGET_RADIUS_M, TARGET_RADIUS_M, (220, 60, 40)))
        spheres.append(Sphere(tx + 0.8, ty + side * 1.4, TARGET_RADIUS_M, TARGET_RADIUS_M, (40, 90, 220)))
        cylinders.append(Cylinder(tx + 1.2, ty - side * 1.0, 0.175, 0.45, (45, 45, 50), name="other"))
        boxes.append(Box(tx + 1.5, ty + side * 2.0, 0.5, 0.4, 0.5, (150, 60, 50), yaw_rad=0.5))
        # A poster of the target's colour on the far wall: same colour, not round, wider than a ball.
        boxes.append(Box(5.95, side * 1.5, 0.05, 0.9, 0.9, TARGET_RGB))
    return Scene(
        spheres=tuple(spheres),
        cylinders=tuple(cylinders),
        boxes=tuple(boxes),
        room=RectRoom(-4.0, -4.0, 6.0, 4.0, height_m=1.2),
        lighting=Lighting(level=light_level),
    )


def camera() -> CameraPose:
    return CameraPose(Pose2D(0.0, 0.0, 0.0), height_m=0.30, forward_m=0.10, tilt_rad=0.0)


def frames(
    intrinsics: CameraIntrinsics,
    count: int,
    *,
    seed: int = 0,
    ranges_m: tuple[float, float] = (0.5, 4.0),
    light_levels: tuple[float, ...] = LIGHT_LEVELS,
    distractors: bool = True,
    noise: KinectNoise | None = None,
) -> Iterator[SyntheticFrame]:
    """``count`` frames, target range uniform in ``ranges_m`` and bearing within ±0.8 of the half
    field of view, light levels cycling; the same seed gives the same frames."""
    rng = np.random.default_rng(seed)
    renderer = Renderer(intrinsics, noise, seed=seed)
    half_fov = math.atan(intrinsics.cx_px / intrinsics.fx_px)
    for i in range(count):
        r = float(rng.uniform(*ranges_m))
        b = float(rng.uniform(-0.8, 0.8) * half_fov)
        level = light_levels[i % len(light_levels)]
        yield _render(renderer, intrinsics, target_scene(r, b, level, distractors), r, b, level)


def _render(renderer: Renderer, intrinsics: CameraIntrinsics, scene: Scene, range_m: float, bearing_rad: float, level: float) -> SyntheticFrame:
    """Render ``scene`` (its first sphere the target) from :func:`camera` with the truth."""
    cam = camera()
    rgb, depth, labels = renderer.render_labels(scene, cam)
    truth = sphere_visibility(intrinsics, cam, scene, scene.spheres[0])
    vv, uu = np.nonzero(labels == LABEL_SPHERE)
    area = int(vv.size)
    u = float(uu.mean()) if area else math.nan
    v = float(vv.mean()) if area else math.nan
    return SyntheticFrame(rgb, depth, truth, u, v, area, range_m, bearing_rad, level)


STILL_DECOY_XY_M = (1.8, -0.55)
"""Where the still-camera sequence's decoy rests: a ball of the target's colour and size, nearer
than the target's path (so it is the bigger of the two in the image) and off it (no occlusion)."""
STILL_PATH_X_M = 2.8
STILL_PATH_Y_M = (1.1, -0.3)
"""The target rolls along x = 2.8 m from y = 1.1 m to −0.3 m (bearing ≈ 21° to −6°)."""


def still_camera_frames(
    intrinsics: CameraIntrinsics, count: int, *, learn_frames: int = 30, seed: int = 0, light_level: float = 1.0
) -> Iterator[SyntheticFrame]:
    """A camera that does not move (recalibration mode, a robot waiting) watching a ball of the
    target's colour and size at rest — what colour and shape cannot tell apart — while the target
    rolls across the view: ``learn_frames`` frames of the empty scene, then ``count`` frames in
    which the target crosses 1.4 m at a constant speed (0.7 m/s, the seed's bound, for 60 frames
    at 30 Hz).  Frames without the target in view have ``visible_area_px == 0``.
    """
    renderer = Renderer(intrinsics, seed=seed)
    cam = camera()
    room = RectRoom(-4.0, -4.0, 6.0, 4.0, height_m=1.2)
    decoy = Sphere(*STILL_DECOY_XY_M, TARGET_RADIUS_M, TARGET_RADIUS_M, TARGET_RGB)
    y0, y1 = STILL_PATH_Y_M
    for i in range(learn_frames + count):
        k = i - learn_frames
        # Before it enters, the target waits behind the camera, out of view.
        x, y = (STILL_PATH_X_M, y0 + (y1 - y0) * k / max(1, count - 1)) if k >= 0 else (-3.0, 0.0)
        target = Sphere(x, y, TARGET_RADIUS_M, TARGET_RADIUS_M, TARGET_RGB, is_target=True)
        scene = Scene(spheres=(target, decoy), room=room, lighting=Lighting(level=light_level))
        dx = x - cam.forward_m
        yield _render(renderer, intrinsics, scene, math.hypot(dx, y), math.atan2(y, dx), light_level)


def accuracy(frames: Sequence[SyntheticFrame], targets: Sequence[TargetObservation]) -> dict[str, float]:
    """Detection rate (centroid within 3 px of the rendered blob's), median centroid error (px)
    and median relative range error of ``targets`` against the frames' ground truth."""
    errors: list[float] = []
    range_errors: list[float] = []
    for f, t in zip(frames, targets, strict=True):
        if not t.detected:
            continue
        e = math.hypot(t.u_px - f.visible_u_px, t.v_px - f.visible_v_px)
        if e > 3.0:
            continue
        errors.append(e)
        proj = f.truth.projection
        if proj is not None and math.isfinite(t.range_m):
            range_errors.append(abs(t.range_m - proj.range_m) / proj.range_m)
    return {
        "detection_rate": len(errors) / max(1, len(frames)),
        "centroid_error_px_median": float(np.median(errors)) if errors else math.nan,
        "range_error_median": float(np.median(range_errors)) if range_errors else math.nan,
    }
