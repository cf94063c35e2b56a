"""The synthetic Kinect: a fast pinhole RGB-D renderer of a ``Scene``.

``Renderer.render(scene, camera)`` returns what ``freenect`` gives a real QBot2: an H×W×3 uint8 RGB
image and an H×W uint16 depth image registered to it, in millimetres, 0 = no reading.

Depth convention (the Kinect's): the value is z along the optical axis, not the length of the ray.
Every pixel's ray is stored with optical z = 1, so the ray parameter t at a hit *is* that depth.

The work is split by what is drawn: :mod:`~qbotd.world.surfaces` (floor tiles, walls),
:mod:`~qbotd.world.objects` (spheres, cylinders, boxes) and :mod:`~qbotd.world.kinect_sensor` (the
Kinect's noise and holes), over the rays and shading of :mod:`~qbotd.world.raycast`.

How it stays fast (see docs/render.md for numbers):

* rays are precomputed once per (intrinsics, mount height, tilt).  A camera that only pitches has
  separable rays: in the camera's level frame (forward, left, up) a pixel's ray is
  (f[row], l[col], up[row]), so most per-frame work is outer products of a column and a row;
* the floor (z = 0) seen from a camera at fixed height and tilt is the same whatever the robot's
  planar pose, so its depth (one value per row) and colour image are cached;
* vertical walls depend only on the ray's horizontal direction: with no tilt that is one value per
  column, computed on a 1×W row and broadcast;
* spheres, cylinders and boxes are ray-cast only inside their projected bounding boxes;
* Kinect artefacts (projector shadows, edge holes) arise only at object silhouettes, so they are
  computed only there; Gaussian noise comes from a seeded pool drawn once, sliced at a random offset
  each frame.

The returned arrays are fresh for every call: the caller may keep or modify them.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from qbotd.core.camera import CameraIntrinsics
from qbotd.world.kinect_sensor import KinectNoise, KinectSensor
from qbotd.world.objects import draw_objects
from qbotd.world.projection import check_camera
from qbotd.world.raycast import (
    F32,
    LABEL_FLOOR,
    SKY_RGB,
    U8,
    U16,
    CameraFrame,
    Rays,
    constant_rgb,
    floor_shade,
    light_vector,
)
from qbotd.world.scene import CameraPose, Lighting, Rgb, Scene
from qbotd.world.surfaces import background_depth, floor_tiles


class Renderer:
    """Renders RGB-D frames of a ``Scene`` as the robot's Kinect would see them.

    One renderer per camera: it owns the seeded noise stream (same seed and the same sequence of
    calls → identical frames) and caches rays and floor per (height, tilt).  Not thread-safe; the
    work is numpy/OpenCV, so call it from a worker thread to keep an event loop free.
    """

    def __init__(
        self, intrinsics: CameraIntrinsics, noise: KinectNoise | None = None, seed: int = 0, *, floor_tile_m: float = 0.0
    ) -> None:
        """``floor_tile_m`` > 0 gives the floor a subtle checkerboard of tiles that size (±4 %
        brightness), fixed in the world — it costs about 1 ms a frame (the floor is then no
        longer the same in every pose); 0 = a plain floor."""
        if floor_tile_m < 0 or not math.isfinite(floor_tile_m):
            raise ValueError(f"floor_tile_m must be a finite number >= 0, got {floor_tile_m}")
        self.floor_tile_m = floor_tile_m
        self.intrinsics = intrinsics
        self.noise = KinectNoise.realistic() if noise is None else noise
        self.seed = seed
        self.sensor = KinectSensor(intrinsics, self.noise, seed)
        self._rays: dict[tuple[float, float], Rays] = {}
        self._floor_rgb: dict[tuple[float, float, Rgb, Lighting], U8] = {}
        self._labels: npt.NDArray[np.uint16] | None = None

    # ---------------------------------------------------------------------------------- public

    def render(
        self, scene: Scene, camera: CameraPose, *, yaw_rate_radps: float = 0.0
    ) -> tuple[U8, U16]:
        """One RGB-D frame: (H×W×3 uint8 RGB, H×W uint16 depth in mm registered to RGB, 0 = none).

        ``yaw_rate_radps`` (the robot's turn rate) only matters with ``noise.motion_blur``.
        """
        self._labels = None
        return self._render(scene, camera, yaw_rate_radps)

    def render_labels(
        self, scene: Scene, camera: CameraPose, *, yaw_rate_radps: float = 0.0
    ) -> tuple[U8, U16, npt.NDArray[np.uint16]]:
        """``render`` plus ground truth: an H×W uint16 label image saying which surface each pixel
        shows (LABEL_NONE, LABEL_FLOOR, LABEL_WALL, LABEL_SPHERE + i, LABEL_CYLINDER + i,
        LABEL_BOX + i with i the object's index in the scene).  Labels ignore noise and holes."""
        intr = self.intrinsics
        self._labels = np.zeros((intr.height_px, intr.width_px), dtype=np.uint16)
        rgb, depth = self._render(scene, camera, yaw_rate_radps)
        labels = self._labels
        self._labels = None
        return rgb, depth, labels

    def depth_m(self, scene: Scene, camera: CameraPose) -> F32:
        """Noise-free, unlimited z-depth in metres (inf = nothing), for ground truth and tests."""
        self._labels = None
        check_camera(camera)
        rays = self._rays_for(camera)
        frame = self._frame(scene, camera)
        z = background_depth(scene, rays, frame, None, None)
        draw_objects(self.intrinsics, scene, rays, frame, z, None, None)
        return z

    # ---------------------------------------------------------------------------------- stages

    def _render(self, scene: Scene, camera: CameraPose, yaw_rate_radps: float) -> tuple[U8, U16]:
        check_camera(camera)
        rays = self._rays_for(camera)
        frame = self._frame(scene, camera)
        rgb = self._floor_image(scene, rays).copy()
        if self.floor_tile_m > 0:
            floor_tiles(scene, rays, frame, rgb, self.floor_tile_m)
        z = background_depth(scene, rays, frame, rgb, self._labels)
        boxes = draw_objects(self.intrinsics, scene, rays, frame, z, rgb, self._labels)
        depth = self.sensor.depth(z, boxes)
        self.sensor.rgb(rgb, yaw_rate_radps)
        return rgb, depth

    def _rays_for(self, camera: CameraPose) -> Rays:
        key = (camera.height_m, camera.tilt_rad)
        rays = self._rays.get(key)
        if rays is None:
            if len(self._rays) > 16:
                self._rays.clear()
            rays = self._rays[key] = Rays(self.intrinsics, camera.height_m, camera.tilt_rad)
        return rays

    def _frame(self, scene: Scene, camera: CameraPose) -> CameraFrame:
        pose = camera.robot
        c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
        lx, ly, lz = light_vector(scene.lighting)
        return CameraFrame(
            x_m=pose.x_m + c * camera.forward_m,
            y_m=pose.y_m + s * camera.forward_m,
            cos_t=c,
            sin_t=s,
            light=(c * lx + s * ly, -s * lx + c * ly, lz),
        )

    def _floor_image(self, scene: Scene, rays: Rays) -> U8:
        """Floor below the horizon, sky above: independent of the robot's planar pose, cached."""
        key = (rays.height_m, rays.tilt_rad, scene.floor_color, scene.lighting)
        img = self._floor_rgb.get(key)
        if img is None:
            if len(self._floor_rgb) > 16:
                self._floor_rgb.clear()
            lighting = scene.lighting
            floor = constant_rgb(scene.floor_color, floor_shade(lighting))
            sky = constant_rgb(SKY_RGB, lighting.level)
            img = np.empty((rays.h, rays.w, 3), dtype=np.uint8)
            img[:] = sky
            img[rays.floor_rows] = floor
            img.flags.writeable = False
            self._floor_rgb[key] = img
        if self._labels is not None:
            self._labels[rays.floor_rows] = LABEL_FLOOR
        return img
