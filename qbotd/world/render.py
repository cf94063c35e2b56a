"""The synthetic Kinect: a fast pinhole RGB-D renderer of a ``Scene``.

``Renderer.render(scene, camera)`` returns what ``freenect`` gives a real QBot2: an H×W×3 uint8 RGB
image and an H×W uint16 depth image registered to it, in millimetres, 0 = no reading.

Depth convention (the Kinect's): the value is z along the optical axis, not the length of the ray.
Every pixel's ray is stored with optical z = 1, so the ray parameter t at a hit *is* that depth.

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
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Literal

import cv2
import numpy as np
import numpy.typing as npt

from qbotd.codecs.kinect import RAW_OFFSET, RAW_SLOPE
from qbotd.core.camera import CameraIntrinsics
from qbotd.world.projection import check_camera, project_sphere
from qbotd.world.scene import Box, CameraPose, Cylinder, Lighting, Rgb, Scene, Sphere

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]
U16 = npt.NDArray[np.uint16]
BoolA = npt.NDArray[np.bool_]

SKY_RGB: Rgb = (228, 230, 234)
"""What the camera sees where no surface is (above the walls): a bright ceiling."""

# Label values of ``Renderer.render_labels``.
LABEL_NONE = 0
LABEL_FLOOR = 1
LABEL_WALL = 2
LABEL_SPHERE = 1000
"""Sphere i of the scene has label LABEL_SPHERE + i."""
LABEL_CYLINDER = 2000
LABEL_BOX = 3000


DepthModel = Literal["none", "quadratic", "disparity"]
DEPTH_MODELS: tuple[DepthModel, ...] = ("none", "quadratic", "disparity")


@dataclass(frozen=True, slots=True)
class KinectNoise:
    """What makes the synthetic Kinect look like a real one.  All randomness is seeded.

    Depth: readings only between ``min_range_m`` and ``max_range_m``; Gaussian range noise with
    σ = ``depth_sigma_mm_per_m2``·z² (z in m) — in the "disparity" model it is applied to the
    11-bit disparity the Kinect really measures and then quantised to whole disparity steps, which
    reproduces the Kinect's z²-growing step size; always whole millimetres.  Holes: the IR
    projector sits ``projector_baseline_m`` to the right of the IR camera, so background just left
    of a nearer object gets no reading (a shadow band f·b·(1/z_near − 1/z_far) pixels wide);
    silhouette pixels (a neighbour differs by more than ``edge_jump_fraction`` of the depth) lose
    their reading with probability ``edge_hole_probability``; ``dropout_probability`` removes
    random isolated pixels.

    RGB: additive Gaussian noise of ``rgb_sigma`` grey levels; optional horizontal motion blur
    from the camera's yaw rate over ``exposure_s`` (needs ``render(..., yaw_rate_radps=...)``).
    """

    depth_model: DepthModel = "quadratic"
    depth_sigma_mm_per_m2: float = 2.0
    min_range_m: float = 0.5
    max_range_m: float = 4.0
    projector_shadow: bool = True
    projector_baseline_m: float = 0.075
    edge_holes: bool = True
    edge_hole_probability: float = 0.5
    edge_jump_fraction: float = 0.05
    dropout_probability: float = 0.0
    rgb_sigma: float = 2.0
    motion_blur: bool = False
    exposure_s: float = 0.02

    def __post_init__(self) -> None:
        if self.depth_model not in DEPTH_MODELS:
            raise ValueError(f"depth_model must be one of {', '.join(DEPTH_MODELS)}, got {self.depth_model!r}")
        if not 0.0 <= self.min_range_m < self.max_range_m:
            raise ValueError(f"need 0 <= min_range_m < max_range_m, got {self.min_range_m}, {self.max_range_m}")
        for name in ("edge_hole_probability", "dropout_probability"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {p}")
        for name in ("depth_sigma_mm_per_m2", "rgb_sigma", "exposure_s", "projector_baseline_m", "edge_jump_fraction"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")

    @classmethod
    def ideal(cls) -> KinectNoise:
        """No noise, no holes, no blur — but still the Kinect's 0.5–4 m range and mm quantisation."""
        return cls(
            depth_model="none",
            projector_shadow=False,
            edge_holes=False,
            dropout_probability=0.0,
            rgb_sigma=0.0,
            motion_blur=False,
        )

    @classmethod
    def realistic(cls) -> KinectNoise:
        """The default: a Kinect v1 as the seed's robots had it."""
        return cls()

    def with_(self, **changes: object) -> KinectNoise:
        """A copy with some fields changed."""
        return replace(self, **changes)  # type: ignore[arg-type]


def shade_factor(lighting: Lighting, lambert: float | F64) -> float | F64:
    """Brightness multiplier of an albedo: level·(ambient + (1 − ambient)·max(0, cos incidence))."""
    return lighting.level * (lighting.ambient + (1.0 - lighting.ambient) * lambert)


def _floor_shade(lighting: Lighting) -> float:
    """Brightness factor of the (horizontal, upward-facing) floor."""
    return float(shade_factor(lighting, max(0.0, _light_vector(lighting)[2])))


def _light_vector(lighting: Lighting) -> tuple[float, float, float]:
    """Unit vector pointing *towards* the light (world frame)."""
    dx, dy, dz = lighting.direction
    n = math.sqrt(dx * dx + dy * dy + dz * dz) or 1.0
    return -dx / n, -dy / n, -dz / n


@lru_cache(maxsize=256)
def _palette(color: Rgb, lighting: Lighting) -> U8:
    """256×1×3 LUT: the colour of an albedo at lambert = i/255 (hue kept, value varies)."""
    factor = np.asarray(shade_factor(lighting, np.arange(256) / 255.0))
    lut = np.clip(np.asarray(color, dtype=np.float64)[None, :] * factor[:, None] + 0.5, 0.0, 255.0)
    out: U8 = lut.astype(np.uint8).reshape(256, 1, 3)
    out.flags.writeable = False
    return out


def _constant_rgb(color: Rgb, factor: float) -> tuple[int, int, int]:
    return (
        int(min(255.0, max(0.0, color[0] * factor + 0.5))),
        int(min(255.0, max(0.0, color[1] * factor + 0.5))),
        int(min(255.0, max(0.0, color[2] * factor + 0.5))),
    )


_NO_WALL = 5


def _wall_tops(scene: Scene) -> F64:
    """Wall-top height by wall id (room faces 0–3, chamber 4, none 5 → +inf: never over)."""
    room_h = scene.room.height_m if scene.room is not None else 0.0
    ch_h = scene.chamber.height_m if scene.chamber is not None else 0.0
    return np.array([room_h] * 4 + [ch_h, np.inf])


def _wall_colours(scene: Scene, wid: npt.NDArray[np.intp], lam: F64) -> U8:
    """Shaded wall colour per ray (same leading shape as ``wid``, plus 3)."""
    albedo = np.zeros((6, 3))
    if scene.room is not None:
        albedo[:4] = scene.room.color
    if scene.chamber is not None:
        albedo[4] = scene.chamber.color
    factor = np.asarray(shade_factor(scene.lighting, lam))
    out: U8 = np.ascontiguousarray(np.clip(albedo[wid] * factor[..., None] + 0.5, 0.0, 255.0).astype(np.uint8))
    return out


@lru_cache(maxsize=32)
def _constant_image(shape: tuple[int, ...], colour: tuple[int, int, int]) -> U8:
    """A read-only image of one colour (source for masked copies)."""
    img = np.empty(shape, dtype=np.uint8)
    img[:] = colour
    img.flags.writeable = False
    return img


def _inside_room(scene: Scene, frame: _Frame) -> bool:
    """Whether the camera is inside the room (or there is no room)."""
    r = scene.room
    return r is None or (r.min_x_m < frame.x_m < r.max_x_m and r.min_y_m < frame.y_m < r.max_y_m)


class _Rays:
    """Per-pixel rays of one (intrinsics, height, tilt), in the camera's level frame.

    Level frame: origin at the optical centre, axes forward / left / up with forward the robot's
    heading.  The ray of pixel (v, u) is (fwd[v], left[u], up[v]) (optical z = 1), so its
    parameter is the Kinect depth.  ``fwd`` has shape (1, 1) when the camera is not tilted (all rows
    equal), else (H, 1): results that depend only on the horizontal direction then come out 1×W.
    """

    def __init__(self, intr: CameraIntrinsics, height_m: float, tilt_rad: float) -> None:
        h, w = intr.height_px, intr.width_px
        self.h, self.w = h, w
        xn = (np.arange(w, dtype=np.float64) - intr.cx_px) / intr.fx_px
        yn = (np.arange(h, dtype=np.float64) - intr.cy_px) / intr.fy_px
        c, s = math.cos(tilt_rad), math.sin(tilt_rad)
        self.left = (-xn)[None, :]
        self.up = (-s - c * yn)[:, None]
        fwd = (c - s * yn)[:, None]
        self.fwd = fwd[:1] if tilt_rad == 0.0 else fwd
        self.height_m = height_m
        self.tilt_rad = tilt_rad
        self.len2_row = (yn * yn + 1.0)[:, None]
        self.len2_col = (xn * xn)[None, :]
        with np.errstate(divide="ignore"):
            floor_t = np.where(self.up < -1e-12, height_m / -np.minimum(self.up, -1e-12), np.inf)
        self.floor_t = floor_t.astype(np.float32)  # (H, 1)
        self.fwd32 = self.fwd.astype(np.float32)
        self.left32 = self.left.astype(np.float32)
        self.up32 = self.up.astype(np.float32)
        self.len2_row32 = self.len2_row.astype(np.float32)
        self.len2_col32 = self.len2_col.astype(np.float32)
        self.floor_t_full = np.ascontiguousarray(np.broadcast_to(self.floor_t, (h, w)))
        self.floor_rows = self.floor_t[:, 0] < np.inf
        self.neg_up = np.ascontiguousarray(-self.up[:, 0])
        """−up per row: increasing down the image (for searchsorted)."""
        self.rows_full = np.ascontiguousarray(np.broadcast_to(np.arange(h, dtype=np.uint16)[:, None], (h, w)))

    def fwd_rows(self, r0: int, r1: int) -> F64:
        return self.fwd if self.fwd.shape[0] == 1 else self.fwd[r0:r1]


@dataclass(frozen=True, slots=True)
class _Frame:
    """The camera for one render, in the numbers the ray casters need."""

    x_m: float
    y_m: float
    cos_t: float
    sin_t: float
    light: tuple[float, float, float]
    """Towards-the-light unit vector in the level frame."""

    def to_level(self, wx: float, wy: float) -> tuple[float, float]:
        dx, dy = wx - self.x_m, wy - self.y_m
        return self.cos_t * dx + self.sin_t * dy, -self.sin_t * dx + self.cos_t * dy


@lru_cache(maxsize=8)
def _normal_pool(seed: int, size: int) -> F32:
    """A seeded pool of standard normals (shared by renderers with the same seed)."""
    pool = np.random.default_rng([seed, 0x4B1]).standard_normal(size, dtype=np.float32)
    pool.flags.writeable = False
    return pool


@lru_cache(maxsize=8)
def _rgb_noise_pool(seed: int, size: int, sigma: float) -> tuple[U8, U8]:
    """Seeded Gaussian RGB noise, split in a positive and a negative uint8 part (cv2 saturates)."""
    noise = np.rint(np.random.default_rng([seed, 0x4B2]).normal(0.0, sigma, size))
    pos = np.clip(noise, 0, 255).astype(np.uint8)
    neg = np.clip(-noise, 0, 255).astype(np.uint8)
    pos.flags.writeable = False
    neg.flags.writeable = False
    return pos, neg


_POOL_SLACK = 1 << 16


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
        self._rng = np.random.default_rng([seed, 0x4B0])
        self._rays: dict[tuple[float, float], _Rays] = {}
        self._floor_rgb: dict[tuple[float, float, Rgb, Lighting], U8] = {}
        n = intrinsics.width_px * intrinsics.height_px
        self._npool = _normal_pool(seed, n + _POOL_SLACK)
        # depth noise pre-scaled by its σ (metres per m², or disparity units): one multiply less a frame
        nz = self.noise
        sigma = nz.depth_sigma_mm_per_m2 * 1e-3
        self._zpool = self._npool * np.float32(sigma / -RAW_SLOPE if nz.depth_model == "disparity" else sigma)
        self._rgb_pool: tuple[U8, U8] | None = None
        if self.noise.rgb_sigma > 0:
            self._rgb_pool = _rgb_noise_pool(seed, 3 * n + 3 * _POOL_SLACK, self.noise.rgb_sigma)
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
        z = self._background_depth(scene, rays, frame, None)
        self._draw_objects(scene, rays, frame, z, None)
        return z

    # ---------------------------------------------------------------------------------- stages

    def _render(self, scene: Scene, camera: CameraPose, yaw_rate_radps: float) -> tuple[U8, U16]:
        check_camera(camera)
        rays = self._rays_for(camera)
        frame = self._frame(scene, camera)
        rgb = self._floor_image(scene, rays).copy()
        if self.floor_tile_m > 0:
            self._floor_tiles(scene, rays, frame, rgb)
        z = self._background_depth(scene, rays, frame, rgb)
        boxes = self._draw_objects(scene, rays, frame, z, rgb)
        depth = self._kinect_depth(z, boxes)
        self._sensor_rgb(rgb, yaw_rate_radps)
        return rgb, depth

    def _rays_for(self, camera: CameraPose) -> _Rays:
        key = (camera.height_m, camera.tilt_rad)
        rays = self._rays.get(key)
        if rays is None:
            if len(self._rays) > 16:
                self._rays.clear()
            rays = self._rays[key] = _Rays(self.intrinsics, camera.height_m, camera.tilt_rad)
        return rays

    def _frame(self, scene: Scene, camera: CameraPose) -> _Frame:
        pose = camera.robot
        c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
        lx, ly, lz = _light_vector(scene.lighting)
        return _Frame(
            x_m=pose.x_m + c * camera.forward_m,
            y_m=pose.y_m + s * camera.forward_m,
            cos_t=c,
            sin_t=s,
            light=(c * lx + s * ly, -s * lx + c * ly, lz),
        )

    def _floor_image(self, scene: Scene, rays: _Rays) -> U8:
        """Floor below the horizon, sky above: independent of the robot's planar pose, cached."""
        key = (rays.height_m, rays.tilt_rad, scene.floor_color, scene.lighting)
        img = self._floor_rgb.get(key)
        if img is None:
            if len(self._floor_rgb) > 16:
                self._floor_rgb.clear()
            lighting = scene.lighting
            floor = _constant_rgb(scene.floor_color, _floor_shade(lighting))
            sky = _constant_rgb(SKY_RGB, lighting.level)
            img = np.empty((rays.h, rays.w, 3), dtype=np.uint8)
            img[:] = sky
            img[rays.floor_rows] = floor
            img.flags.writeable = False
            self._floor_rgb[key] = img
        if self._labels is not None:
            self._labels[rays.floor_rows] = LABEL_FLOOR
        return img

    def _floor_tiles(self, scene: Scene, rays: _Rays, frame: _Frame, rgb: U8) -> None:
        """Darken every other floor tile by 8 % (world-fixed checkerboard of ``floor_tile_m``)."""
        rows = np.nonzero(rays.floor_rows)[0]
        if rows.size == 0:
            return
        r0 = int(rows[0])
        t = rays.floor_t[r0:].astype(np.float64)  # (rows, 1) ray parameter at the floor
        f = rays.fwd if rays.fwd.shape[0] == 1 else rays.fwd[r0:]
        inv = 1.0 / self.floor_tile_m
        # Floor point of each pixel in tile units = (camera + t·(dx, dy)) / tile, with (dx, dy) the
        # ray's world direction: per row an offset plus a multiple of left[col].  The offsets are
        # reduced modulo 2 tiles (parity is all that matters) so float32 keeps its precision.
        ax = np.mod((frame.x_m + t * frame.cos_t * f) * inv, 2.0).astype(np.float32)
        ay = np.mod((frame.y_m + t * frame.sin_t * f) * inv, 2.0).astype(np.float32)
        gx = ax + (t * (-frame.sin_t * inv)).astype(np.float32) * rays.left32
        gy = ay + (t * (frame.cos_t * inv)).astype(np.float32) * rays.left32
        np.floor(gx, out=gx)
        np.floor(gy, out=gy)
        gx += gy
        odd = (gx.astype(np.int32) & 1).astype(np.uint8)
        floor = _constant_rgb(scene.floor_color, 0.92 * _floor_shade(scene.lighting))
        cv2.copyTo(_constant_image((rgb.shape[0] - r0, rgb.shape[1], 3), floor), odd, rgb[r0:])

    def _background_depth(self, scene: Scene, rays: _Rays, frame: _Frame, rgb: U8 | None) -> F32:
        """Depth (float32 m, inf = nothing) of floor and walls; paints the walls into ``rgb``."""
        z = rays.floor_t_full.copy()
        if scene.room is None and scene.chamber is None:
            return z
        if scene.room is not None and scene.chamber is not None:
            # Both: draw each wall system z-tested, so a ray over the nearer one's top can still
            # meet the farther one.
            self._walls_into(Scene(room=scene.room, lighting=scene.lighting), rays, frame, z, rgb)
            return self._walls_into(Scene(chamber=scene.chamber, lighting=scene.lighting), rays, frame, z, rgb, ztest=True)
        return self._walls_into(scene, rays, frame, z, rgb)

    def _walls_into(self, scene: Scene, rays: _Rays, frame: _Frame, z: F32, rgb: U8 | None, ztest: bool = False) -> F32:
        """Draw the scene's walls into ``z`` (and ``rgb``) where they are nearer.  Without
        ``ztest`` the untilted fast path assumes ``z`` holds only the floor."""
        if rays.fwd.shape[0] != 1 and _inside_room(scene, frame):
            return self._tilted_walls(scene, rays, frame, z, rgb)
        hits = self._walls(scene, rays, frame)
        if hits is None:
            return z
        t, wid, lam = hits
        top_minus_h = _wall_tops(scene)[wid] - rays.height_m
        colour = _wall_colours(scene, wid, lam)
        if t.shape[0] == 1:
            # Untilted camera: one hit per column.  The wall shows on rows [v_top, v_bot): below the
            # row where the ray passes over the wall's top (t·up ≤ top − h) and above the row where
            # the floor is nearer (t·(−up) < h).  −up increases down the image, so both are
            # searchsorted row indices.
            tt = t[0]
            neg_up = rays.neg_up
            with np.errstate(divide="ignore", invalid="ignore"):
                v_top = np.searchsorted(neg_up, -top_minus_h[0] / tt, side="left")
                v_bot = np.searchsorted(neg_up, rays.height_m / tt, side="left")
            v_top[~np.isfinite(tt)] = rays.h
            mask = cv2.bitwise_and(
                cv2.compare(rays.rows_full, cv2.repeat(v_top.astype(np.uint16)[None, :], rays.h, 1), cv2.CMP_GE),
                cv2.compare(rays.rows_full, cv2.repeat(v_bot.astype(np.uint16)[None, :], rays.h, 1), cv2.CMP_LT),
            )
            t_img = cv2.repeat(tt.astype(np.float32)[None, :], rays.h, 1)
            if ztest:
                mask = cv2.bitwise_and(mask, cv2.compare(t_img, z, cv2.CMP_LT))
            cv2.copyTo(t_img, mask, z)
            if rgb is not None:
                cv2.copyTo(cv2.repeat(colour, rays.h, 1), mask, rgb)
            shown = mask > 0
        else:
            with np.errstate(invalid="ignore"):
                shown = ~(t * rays.up > top_minus_h) & (t < z)
            np.copyto(z, t.astype(np.float32), where=shown)
            if rgb is not None:
                cv2.copyTo(colour, shown.view(np.uint8), rgb)
        if self._labels is not None:
            self._labels[shown] = LABEL_WALL
        return z

    def _tilted_walls(self, scene: Scene, rays: _Rays, frame: _Frame, z: F32, rgb: U8 | None) -> F32:
        """Walls for a tilted camera inside the room (rays differ per row and column).

        A vertical plane with outward normal n at distance d is hit at t = d / (n·ray); n·ray is
        α·fwd[row] + β·left[col], an outer sum, so from inside the room the wall seen is the one
        with the largest n·ray/d.  The chamber is a per-pixel quadratic."""
        c, s = frame.cos_t, frame.sin_t
        f, lft = rays.fwd32, rays.left32
        lx, ly, _ = frame.light
        wlx, wly = c * lx - s * ly, s * lx + c * ly
        t: F32 | None = None
        faces: list[tuple[F32, tuple[int, int, int]]] = []
        if scene.room is not None:
            room = scene.room
            planes = (
                (-1.0, 0.0, frame.x_m - room.min_x_m),
                (1.0, 0.0, room.max_x_m - frame.x_m),
                (0.0, -1.0, frame.y_m - room.min_y_m),
                (0.0, 1.0, room.max_y_m - frame.y_m),
            )
            for nx, ny, d in planes:
                d = max(d, 1e-6)
                v = f * np.float32((nx * c + ny * s) / d) + lft * np.float32((-nx * s + ny * c) / d)
                lam = max(0.0, -(nx * wlx + ny * wly))  # the inner face's normal is −n
                faces.append((v, _constant_rgb(room.color, float(shade_factor(scene.lighting, lam)))))
            invz = np.maximum(np.maximum(faces[0][0], faces[1][0]), np.maximum(faces[2][0], faces[3][0]))
            with np.errstate(divide="ignore"):
                t = np.divide(np.float32(1.0), invz)
            room_invz = invz
            top_minus_h0 = room.height_m - rays.height_m
            if scene.chamber is None and top_minus_h0 > 0:
                # Camera below the top, z = floor only: "below the top" (t·up ≤ T ⇔ invz ≥ up/T)
                # and "before the floor" (invz > 1/t_floor) are both per-row thresholds on invz.
                with np.errstate(divide="ignore"):
                    thr = np.maximum(rays.up32 / np.float32(top_minus_h0), np.float32(1.0) / rays.floor_t)
                shown_room = invz > thr
                m8r = shown_room.view(np.uint8)
                cv2.copyTo(t, m8r, z)
                if rgb is not None:
                    walls_rgb = _constant_image(rgb.shape, faces[0][1]).copy()
                    for v, colour in faces[1:]:
                        cv2.copyTo(_constant_image(rgb.shape, colour), cv2.compare(v, invz, cv2.CMP_EQ), walls_rgb)
                    cv2.copyTo(walls_rgb, m8r, rgb)
                if self._labels is not None:
                    self._labels[shown_room] = LABEL_WALL
                return z
        chamber_near: BoolA | None = None
        chamber_rgb: U8 | None = None
        if scene.chamber is not None:
            ch = scene.chamber
            ox, oy = frame.x_m - ch.x_m, frame.y_m - ch.y_m
            of, ol = c * ox + s * oy, -s * ox + c * oy  # level-frame offset from the chamber's centre
            a = f * f + lft * lft
            b = f * np.float32(of) + lft * np.float32(ol)
            cc = np.float32(of * of + ol * ol - ch.radius_m**2)
            disc = b * b - a * cc
            with np.errstate(invalid="ignore", divide="ignore"):
                sq = np.sqrt(np.maximum(disc, 0))
                if cc < 0:
                    tc = (sq - b) / a  # from inside: the far crossing
                else:
                    tc = np.where((disc >= 0) & (b < 0), cc / (sq - b), np.float32(np.inf))
                hf, hl = tc * f + np.float32(of), tc * lft + np.float32(ol)  # hit point from the centre
                flip = np.where(hf * f + hl * lft > 0, np.float32(-1.0 / ch.radius_m), np.float32(1.0 / ch.radius_m))
                lam_c = np.clip((hf * np.float32(lx) + hl * np.float32(ly)) * flip, 0.0, 1.0)
            tc32: F32 = tc.astype(np.float32)
            if rgb is not None:
                idx = (lam_c * np.float32(255.0) + np.float32(0.5)).astype(np.uint8)
                chamber_rgb = np.asarray(cv2.LUT(cv2.merge((idx, idx, idx)), _palette(ch.color, scene.lighting)), dtype=np.uint8)
            if t is None:
                t, chamber_near = tc32, np.ones(tc32.shape, dtype=bool)
            else:
                chamber_near = tc32 < t
                np.minimum(t, tc32, out=t)
        assert t is not None
        if scene.room is not None and scene.chamber is not None and chamber_near is not None:
            top_minus_h: float | F32 = np.where(chamber_near, np.float32(scene.chamber.height_m), np.float32(scene.room.height_m)) - np.float32(rays.height_m)
        else:
            top_minus_h = (scene.room.height_m if scene.room is not None else scene.chamber.height_m if scene.chamber is not None else 0.0) - rays.height_m
        with np.errstate(invalid="ignore"):
            shown = (t * rays.up32 <= top_minus_h) & (t < z)
        m8 = shown.view(np.uint8)
        cv2.copyTo(t, m8, z)
        if rgb is not None:
            for v, colour in faces:
                face = cv2.bitwise_and(cv2.compare(v, room_invz, cv2.CMP_EQ), m8)
                cv2.copyTo(_constant_image(rgb.shape, colour), face, rgb)
            if chamber_rgb is not None and chamber_near is not None:
                cv2.copyTo(chamber_rgb, (shown & chamber_near).view(np.uint8), rgb)
        if self._labels is not None:
            self._labels[shown] = LABEL_WALL
        return z

    def _walls(self, scene: Scene, rays: _Rays, frame: _Frame) -> tuple[F64, npt.NDArray[np.intp], F64] | None:
        """First hit of every ray with the room walls or the chamber wall, ignoring wall tops.

        Only the horizontal ray direction matters, so the arrays are 1×W for an untilted camera
        and H×W otherwise.  Returns (t, wall id, lambert): t = inf where nothing is hit; wall ids
        0–3 are the room's x-min, x-max, y-min, y-max faces, 4 the chamber, 5 none."""
        if scene.room is None and scene.chamber is None:
            return None
        fwd, left = rays.fwd, rays.left
        dx = frame.cos_t * fwd - frame.sin_t * left
        dy = frame.sin_t * fwd + frame.cos_t * left
        shape = np.broadcast_shapes(dx.shape, (1, rays.w))
        best_t = np.full(shape, np.inf)
        wid = np.full(shape, _NO_WALL, dtype=np.intp)
        lam = np.zeros(shape)
        lx, ly, _ = frame.light
        wlx = frame.cos_t * lx - frame.sin_t * ly  # towards-the-light, world frame
        wly = frame.sin_t * lx + frame.cos_t * ly
        with np.errstate(divide="ignore", invalid="ignore"):
            if scene.room is not None:
                room = scene.room
                faces = (
                    (room.min_x_m, dx, frame.x_m, dy, frame.y_m, room.min_y_m, room.max_y_m),
                    (room.max_x_m, dx, frame.x_m, dy, frame.y_m, room.min_y_m, room.max_y_m),
                    (room.min_y_m, dy, frame.y_m, dx, frame.x_m, room.min_x_m, room.max_x_m),
                    (room.max_y_m, dy, frame.y_m, dx, frame.x_m, room.min_x_m, room.max_x_m),
                )
                for k, (value, d, o, d_other, o_other, lo, hi) in enumerate(faces):
                    t = (value - o) / d
                    other = o_other + t * d_other
                    ok = (t > 1e-9) & (other >= lo - 1e-9) & (other <= hi + 1e-9) & (t < best_t)
                    best_t = np.where(ok, t, best_t)
                    wid = np.where(ok, k, wid)
                # The face seen is the one whose normal points back along the ray.
                wall_normals = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
                inward = wall_normals @ np.array([wlx, wly])
                lam = np.where(wid < 4, np.maximum(0.0, np.append(inward, 0.0)[np.minimum(wid, 4)]), lam)
            if scene.chamber is not None:
                ch = scene.chamber
                ox, oy = frame.x_m - ch.x_m, frame.y_m - ch.y_m
                a = dx * dx + dy * dy
                b = ox * dx + oy * dy
                c = ox * ox + oy * oy - ch.radius_m**2
                disc = b * b - a * c
                sq = np.sqrt(np.maximum(disc, 0.0))
                t_near, t_far = (-b - sq) / a, (-b + sq) / a
                t = np.where(t_near > 1e-9, t_near, t_far)
                ok = (disc >= 0) & (t > 1e-9) & (t < best_t)
                nx, ny = (ox + t * dx) / ch.radius_m, (oy + t * dy) / ch.radius_m
                facing = np.where(nx * dx + ny * dy > 0, -1.0, 1.0)  # the normal that faces the ray
                best_t = np.where(ok, t, best_t)
                wid = np.where(ok, 4, wid)
                lam = np.where(ok, np.maximum(0.0, facing * (nx * wlx + ny * wly)), lam)
        return best_t, wid, lam

    # ---------------------------------------------------------------------------------- objects

    def _bbox(self, rays: _Rays, frame: _Frame, corners: list[tuple[float, float, float]]) -> tuple[int, int, int, int] | None:
        """Pixel rectangle (r0, r1, c0, c1) covering world points ``corners``; None if behind."""
        intr = self.intrinsics
        c, s = math.cos(rays.tilt_rad), math.sin(rays.tilt_rad)
        us: list[float] = []
        vs: list[float] = []
        behind = 0
        if not all(math.isfinite(v) for corner in corners for v in corner):
            return None  # an object with a NaN/inf coordinate cannot be drawn
        for wx, wy, wz in corners:
            f, lft = frame.to_level(wx, wy)
            up = wz - rays.height_m
            z_opt = c * f - s * up
            if z_opt <= 1e-3:
                behind += 1
                continue
            us.append(intr.fx_px * -lft / z_opt + intr.cx_px)
            vs.append(intr.fy_px * (-s * f - c * up) / z_opt + intr.cy_px)
        if behind == len(corners):
            return None
        if behind:
            # straddles the camera plane: the projection is unbounded; cast over the whole image
            return 0, rays.h, 0, rays.w
        r0 = max(0, int(math.floor(min(vs))) - 1)
        r1 = min(rays.h, int(math.ceil(max(vs))) + 2)
        c0 = max(0, int(math.floor(min(us))) - 1)
        c1 = min(rays.w, int(math.ceil(max(us))) + 2)
        if r0 >= r1 or c0 >= c1:
            return None
        return r0, r1, c0, c1

    def _sphere_bbox(self, rays: _Rays, frame: _Frame, sph: Sphere) -> tuple[int, int, int, int] | None:
        """Pixel rectangle around the sphere's exact image ellipse (its bounding cube's if the
        sphere reaches behind the camera plane)."""
        f, lft = frame.to_level(sph.x_m, sph.y_m)
        up = sph.z_m - rays.height_m
        c, s = math.cos(rays.tilt_rad), math.sin(rays.tilt_rad)
        proj = project_sphere(self.intrinsics, (-lft, -s * f - c * up, c * f - s * up), sph.radius_m)
        if proj is None or not math.isfinite(proj.u_px):
            r = sph.radius_m
            corners = [(sph.x_m + a * r, sph.y_m + b * r, sph.z_m + k * r) for a in (-1, 1) for b in (-1, 1) for k in (-1, 1)]
            return self._bbox(rays, frame, corners)
        ca, sa = math.cos(proj.angle_rad), math.sin(proj.angle_rad)
        a, b = proj.semi_major_px, proj.semi_minor_px
        hw = math.sqrt((a * ca) ** 2 + (b * sa) ** 2) + 1.0
        hh = math.sqrt((a * sa) ** 2 + (b * ca) ** 2) + 1.0
        r0, r1 = max(0, int(math.floor(proj.v_px - hh))), min(rays.h, int(math.ceil(proj.v_px + hh)) + 1)
        c0, c1 = max(0, int(math.floor(proj.u_px - hw))), min(rays.w, int(math.ceil(proj.u_px + hw)) + 1)
        if r0 >= r1 or c0 >= c1:
            return None
        return r0, r1, c0, c1

    def _draw_objects(
        self, scene: Scene, rays: _Rays, frame: _Frame, z: F32, rgb: U8 | None
    ) -> list[tuple[int, int, int, int]]:
        """Ray-cast every object inside its bounding box, z-tested against ``z``.  Returns the
        boxes of the objects drawn (where silhouettes, hence Kinect artefacts, can be)."""
        drawn: list[tuple[int, int, int, int]] = []
        grow = drawn.append

        for i, sph in enumerate(scene.spheres):
            box = self._sphere_bbox(rays, frame, sph)
            if box is not None and self._sphere(scene, rays, frame, sph, box, z, rgb, LABEL_SPHERE + i):
                grow(box)
        for i, cyl in enumerate(scene.cylinders):
            r = cyl.radius_m
            corners = [(cyl.x_m + a * r, cyl.y_m + b * r, hgt) for a in (-1, 1) for b in (-1, 1) for hgt in (0.0, cyl.height_m)]
            box = self._bbox(rays, frame, corners)
            if box is not None and self._cylinder(scene, rays, frame, cyl, box, z, rgb, LABEL_CYLINDER + i):
                grow(box)
        for i, bx in enumerate(scene.boxes):
            cy, sy = math.cos(bx.yaw_rad), math.sin(bx.yaw_rad)
            corners = []
            for a in (-0.5, 0.5):
                for b in (-0.5, 0.5):
                    px, py = a * bx.size_x_m, b * bx.size_y_m
                    for hgt in (0.0, bx.height_m):
                        corners.append((bx.x_m + cy * px - sy * py, bx.y_m + sy * px + cy * py, hgt))
            box = self._bbox(rays, frame, corners)
            if box is not None and self._box(scene, rays, frame, bx, box, z, rgb, LABEL_BOX + i):
                grow(box)
        return drawn

    def _commit(
        self,
        box: tuple[int, int, int, int],
        t: F32 | F64,
        lambert: F32 | F64,
        color: Rgb,
        lighting: Lighting,
        z: F32,
        rgb: U8 | None,
        label: int,
    ) -> bool:
        """Z-test the block's hits against the depth buffer and write the winners."""
        r0, r1, c0, c1 = box
        zb = z[r0:r1, c0:c1]
        t32 = t.astype(np.float32)
        win = t32 < zb
        if not win.any():
            return False
        w8 = win.view(np.uint8)
        cv2.copyTo(t32, w8, zb)
        if rgb is not None:
            with np.errstate(invalid="ignore"):
                idx = np.clip(lambert * np.float32(255.0) + np.float32(0.5), 0.0, 255.0).astype(np.uint8)
            if idx.shape != t.shape:
                idx = np.ascontiguousarray(np.broadcast_to(idx, t.shape))
            shaded = cv2.LUT(cv2.merge((idx, idx, idx)), _palette(color, lighting))
            cv2.copyTo(shaded, w8, rgb[r0:r1, c0:c1])
        if self._labels is not None:
            self._labels[r0:r1, c0:c1][win] = label
        return True

    def _block(self, rays: _Rays, box: tuple[int, int, int, int]) -> tuple[F64, F64, F64]:
        r0, r1, c0, c1 = box
        return rays.fwd_rows(r0, r1), rays.left[:, c0:c1], rays.up[r0:r1]

    def _block32(self, rays: _Rays, box: tuple[int, int, int, int]) -> tuple[F32, F32, F32]:
        r0, r1, c0, c1 = box
        f = rays.fwd32 if rays.fwd32.shape[0] == 1 else rays.fwd32[r0:r1]
        return f, rays.left32[:, c0:c1], rays.up32[r0:r1]

    def _sphere(
        self, scene: Scene, rays: _Rays, frame: _Frame, sph: Sphere, box: tuple[int, int, int, int], z: F32, rgb: U8 | None, label: int
    ) -> bool:
        f, lft, up = self._block32(rays, box)
        sf, sl = frame.to_level(sph.x_m, sph.y_m)
        su = sph.z_m - rays.height_m
        r0, r1, c0, c1 = box
        # |t·d − S|² = r²  →  a t² − 2 b t + c = 0, near root t = c / (b + √(b² − a c)) (stable)
        a = rays.len2_row32[r0:r1] + rays.len2_col32[:, c0:c1]
        b = (f * np.float32(sf) + up * np.float32(su)) + lft * np.float32(sl)
        c = np.float32(sf * sf + sl * sl + su * su - sph.radius_m**2)
        if c <= 0:
            return False  # camera inside the ball
        disc = b * b
        disc -= a * c
        miss = disc < 0
        np.maximum(disc, 0, out=disc)
        np.sqrt(disc, out=disc)
        disc += b
        with np.errstate(divide="ignore"):
            t = c / disc
        t[miss | (b <= 0)] = np.inf
        # Lambert: n·L = (t·(d·L) − S·L) / r
        lf, ll, lu = frame.light
        d_dot_l = (f * np.float32(lf) + up * np.float32(lu)) + lft * np.float32(ll)
        with np.errstate(invalid="ignore"):
            lam = (t * d_dot_l - np.float32(sf * lf + sl * ll + su * lu)) * np.float32(1.0 / sph.radius_m)
        return self._commit(box, t, lam, sph.color, scene.lighting, z, rgb, label)

    def _cylinder(
        self, scene: Scene, rays: _Rays, frame: _Frame, cyl: Cylinder, box: tuple[int, int, int, int], z: F32, rgb: U8 | None, label: int
    ) -> bool:
        f, lft, up = self._block32(rays, box)
        pf, pl = frame.to_level(cyl.x_m, cyl.y_m)
        h = rays.height_m
        top = cyl.height_m - h
        r = cyl.radius_m
        # Side: only the horizontal direction matters — one value per column when untilted.
        a = f * f + lft * lft
        b = f * np.float32(pf) + lft * np.float32(pl)
        c = np.float32(pf * pf + pl * pl - r * r)
        if c <= 0:
            return False  # camera inside (its own body)
        disc = b * b - a * c
        with np.errstate(divide="ignore", invalid="ignore"):
            t_side = c / (b + np.sqrt(np.maximum(disc, 0)))
        t_side[(disc < 0) | (b <= 0)] = np.inf
        lf, ll, lu = frame.light
        with np.errstate(invalid="ignore"):
            lam_side = ((t_side * f - np.float32(pf)) * np.float32(lf) + (t_side * lft - np.float32(pl)) * np.float32(ll)) * np.float32(1.0 / r)
        zh = t_side * up  # hit height relative to the camera
        with np.errstate(invalid="ignore"):
            t = np.where((zh >= np.float32(-h)) & (zh <= np.float32(top)), t_side, np.float32(np.inf))
        lam = np.broadcast_to(lam_side, t.shape)
        if top < 0:
            # camera above the top: the top cap z = height is visible, at t = top / up (rows looking down)
            with np.errstate(divide="ignore", invalid="ignore"):
                t_top = np.where(up < 0, np.float32(top) / up, np.float32(np.inf))
                tf = t_top * f - np.float32(pf)
                tl = t_top * lft - np.float32(pl)
                on_top = (tf * tf + tl * tl <= np.float32(r * r)) & (t_top < t)
            t = np.where(on_top, t_top, t)
            lam = np.where(on_top, np.float32(max(0.0, lu)), lam)
        return self._commit(box, t, lam, cyl.color, scene.lighting, z, rgb, label)

    def _box(
        self, scene: Scene, rays: _Rays, frame: _Frame, bx: Box, box: tuple[int, int, int, int], z: F32, rgb: U8 | None, label: int
    ) -> bool:
        f, lft, up = self._block(rays, box)
        pf, pl = frame.to_level(bx.x_m, bx.y_m)
        # box yaw relative to the camera heading
        psi = bx.yaw_rad - math.atan2(frame.sin_t, frame.cos_t)
        cp, sp = math.cos(psi), math.sin(psi)
        # rays and origin in the box frame (origin = camera)
        rx = cp * f + sp * lft
        ry = -sp * f + cp * lft
        ox, oy = -(cp * pf + sp * pl), -(-sp * pf + cp * pl)
        oz = rays.height_m
        hx, hy = bx.size_x_m / 2, bx.size_y_m / 2
        with np.errstate(invalid="ignore", divide="ignore"):
            tx1, tx2 = (-hx - ox) / rx, (hx - ox) / rx
            ty1, ty2 = (-hy - oy) / ry, (hy - oy) / ry
            tz1, tz2 = (0.0 - oz) / up, (bx.height_m - oz) / up
            nx, ny, nz = np.minimum(tx1, tx2), np.minimum(ty1, ty2), np.minimum(tz1, tz2)
            fx, fy, fz = np.maximum(tx1, tx2), np.maximum(ty1, ty2), np.maximum(tz1, tz2)
            # rays parallel to a slab: inside it → (−inf, inf), outside → empty
            nx, fx = _parallel(rx, ox, hx, -hx, nx, fx)
            ny, fy = _parallel(ry, oy, hy, -hy, ny, fy)
            nz, fz = _parallel(up, oz, bx.height_m, 0.0, nz, fz)
            t_near = np.maximum(np.maximum(nx, ny), nz)
            t_far = np.minimum(np.minimum(fx, fy), fz)
            hit = (t_near <= t_far) & (t_near > 1e-6)
            t = np.where(hit, t_near, np.inf)
        lf, ll, lu = frame.light
        # light in the box frame
        blx, bly = cp * lf + sp * ll, -sp * lf + cp * ll
        lam_x = np.maximum(0.0, -np.sign(rx) * blx)
        lam_y = np.maximum(0.0, -np.sign(ry) * bly)
        lam_z = np.maximum(0.0, -np.sign(up) * lu)
        lam = np.where(t_near == nx, lam_x, np.where(t_near == ny, lam_y, lam_z))
        lam = np.broadcast_to(lam, t.shape)
        return self._commit(box, t, lam, bx.color, scene.lighting, z, rgb, label)

    # ---------------------------------------------------------------------------------- sensor

    def _pool_slice(self, n: int, pool: F32 | None = None) -> F32:
        """n seeded standard normals (or values of ``pool``) at a random offset."""
        src = self._npool if pool is None else pool
        off = int(self._rng.integers(0, src.size - n + 1))
        return src[off : off + n]

    def _kinect_depth(self, z: F32, boxes: list[tuple[int, int, int, int]]) -> U16:
        """Metres (inf = nothing) → Kinect mm with holes, noise, range limits, quantisation."""
        nz = self.noise
        if boxes and (nz.projector_shadow or nz.edge_holes):
            # Holes are found on the clean depth of every object's box, then punched all at once.
            holes: list[tuple[tuple[slice, slice], BoolA]] = []
            fb = self.intrinsics.fx_px * nz.projector_baseline_m
            edge_q = np.float32(_normal_quantile(nz.edge_hole_probability))
            for r0, r1, c0, c1 in boxes:
                if nz.projector_shadow and fb > 0:
                    # shadows fall left of an object, up to f·b/z_near pixels wide
                    near = float(z[r0:r1, c0:c1].min())
                    s0 = max(0, c0 - int(math.ceil(fb / max(near, 0.05))) - 1)
                    region = (slice(r0, r1), slice(s0, c1))
                    holes.append((region, _projector_shadow(z[region], fb)))
                if nz.edge_holes and nz.edge_hole_probability > 0:
                    region = (slice(max(0, r0 - 1), min(z.shape[0], r1 + 1)), slice(max(0, c0 - 1), min(z.shape[1], c1 + 1)))
                    blk = z[region]
                    u = self._pool_slice(blk.size).reshape(blk.shape)
                    holes.append((region, _silhouette(blk, nz.edge_jump_fraction) & (u < edge_q)))
            for region, mask in holes:
                z[region][mask] = 0.0
        # Nothing (inf) and truth far beyond the range → 0 before noise (inf·noise would be NaN).
        cv2.threshold(z, 1.25 * nz.max_range_m, 0.0, cv2.THRESH_TOZERO_INV, dst=z)
        if nz.depth_model == "quadratic" and nz.depth_sigma_mm_per_m2 > 0:
            n = self._pool_slice(z.size, self._zpool).reshape(z.shape)
            cv2.accumulateProduct(cv2.multiply(z, n), z, z)  # z += (σ·N(0,1)·z)·z
        elif nz.depth_model == "disparity" and nz.depth_sigma_mm_per_m2 > 0:
            # Gaussian noise on the 11-bit disparity, then whole disparity steps
            n = self._pool_slice(z.size, self._zpool).reshape(z.shape)
            with np.errstate(divide="ignore"):
                raw = np.float32(1.0) / z
            raw -= np.float32(RAW_OFFSET)
            raw *= np.float32(1.0 / RAW_SLOPE)
            raw += n
            np.rint(raw, out=raw)
            raw *= np.float32(RAW_SLOPE)
            raw += np.float32(RAW_OFFSET)
            with np.errstate(divide="ignore"):
                np.divide(np.float32(1.0), raw, out=z)
            z[~(z > 0)] = 0.0
        if nz.dropout_probability > 0:
            u = self._pool_slice(z.size).reshape(z.shape)
            z[u < np.float32(_normal_quantile(nz.dropout_probability))] = 0.0
        # Range limits on the measured value.
        lo = np.nextafter(np.float32(nz.min_range_m), np.float32(0.0))
        cv2.threshold(z, float(lo), 0.0, cv2.THRESH_TOZERO, dst=z)
        cv2.threshold(z, nz.max_range_m, 0.0, cv2.THRESH_TOZERO_INV, dst=z)
        out = cv2.multiply(z, 1000.0, dtype=cv2.CV_16U)  # rounds to whole millimetres
        return np.asarray(out, dtype=np.uint16)

    def _sensor_rgb(self, rgb: U8, yaw_rate_radps: float) -> None:
        nz = self.noise
        if nz.motion_blur and yaw_rate_radps != 0.0:
            length = abs(yaw_rate_radps) * nz.exposure_s * self.intrinsics.fx_px
            k = int(round(length))
            if k >= 2:
                kernel = np.full((1, k), 1.0 / k, dtype=np.float32)
                cv2.filter2D(rgb, -1, kernel, dst=rgb, borderType=cv2.BORDER_REPLICATE)
        if self._rgb_pool is not None:
            pos, neg = self._rgb_pool
            n = rgb.size
            off = 3 * int(self._rng.integers(0, (pos.size - n) // 3 + 1))
            flat = rgb.reshape(-1, 3)
            cv2.add(flat, pos[off : off + n].reshape(-1, 3), dst=flat)
            cv2.subtract(flat, neg[off : off + n].reshape(-1, 3), dst=flat)


def _parallel(r: F64, o: float, hi: float, lo: float, n: F64, f: F64) -> tuple[F64, F64]:
    """Fix the slab interval of rays parallel to it (division by zero gave nan/±inf)."""
    par = np.abs(r) < 1e-12
    if not par.any():
        return n, f
    inside = lo <= o <= hi
    n = np.where(par, -np.inf if inside else np.inf, n)
    f = np.where(par, np.inf if inside else -np.inf, f)
    return n, f


@lru_cache(maxsize=32)
def _normal_quantile(p: float) -> float:
    """x with P(N(0,1) < x) = p, so "pool value < x" is a seeded Bernoulli(p)."""
    from statistics import NormalDist

    if p <= 0.0:
        return -math.inf
    if p >= 1.0:
        return math.inf
    return NormalDist().inv_cdf(p)


def _projector_shadow(z: F32, f_times_b: float) -> BoolA:
    """Pixels the IR projector (baseline b to the camera's right) cannot light.

    With disparity d = f·b/z (px; inf depth → 0), pixel p is shadowed iff some pixel q to its
    right has d(q) − d(p) > q − p, i.e. max_{q>p}(d(q) − q) > d(p) − p (+ ½ px tolerance).
    Computed on the row-reversed block, where "to the right" becomes a running maximum.
    """
    with np.errstate(divide="ignore"):
        g = np.float32(f_times_b) / z[:, ::-1]  # reversed columns
    g += np.arange(z.shape[1], dtype=np.float32)[None, :]  # −q in original columns, up to a constant
    running = np.maximum.accumulate(g, axis=1)
    shadow = np.zeros(z.shape, dtype=bool)
    rev = shadow[:, ::-1]
    np.greater(running[:, :-1], g[:, 1:] + np.float32(0.5), out=rev[:, 1:])
    return shadow


def _silhouette(z: F32, jump: float) -> BoolA:
    """Pixels whose 4-neighbourhood spans a depth jump of more than ``jump`` of its nearest depth
    (both sides of every silhouette; inf = nothing counts as far)."""
    near: F32 = np.asarray(cv2.erode(z, _CROSS), dtype=np.float32)
    far: F32 = np.asarray(cv2.dilate(z, _CROSS), dtype=np.float32)
    with np.errstate(invalid="ignore"):
        far -= near
        out: BoolA = far > np.float32(jump) * near
    return out


_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
