"""Obstacles from depth: the nearest thing in the driving corridor, and free/blocked sectors.

Every 8th depth pixel (in both directions) is back-projected through the pinhole model and the
camera mount (``qbotd.core.camera``) into the robot frame (x forward, y left, z up, origin on the
floor under the axle).  Per-pixel ray coefficients are precomputed, so a frame costs a few array
operations on 80×60 values.

* Floor: points lower than ``obstacle_floor_margin_m`` are floor (this uses the camera height and
  tilt); points above ``obstacle_max_height_m`` are overhangs.  Both are ignored.
* Target: the target's bounding box (grown by 25 %) is cut out, so the ball is not an obstacle.
* Corridor: |y| ≤ robot radius + ``obstacle_margin_m``, x > 0.  ``nearest_m`` is the x (distance
  ahead of the robot's centre) of the ``obstacle_min_points``-th nearest point in it — a single
  speckle pixel is not a wall.
* Sectors: the horizontal field of view split into ``obstacle_sectors`` equal bearing sectors, left
  to right; a sector is blocked when at least ``obstacle_min_points`` obstacle points in it lie
  within ``obstacle_sector_range_m`` (planar distance from the robot's centre).
* ``valid_fraction``: share of the pixels in the corridor's image columns (its width at 1 m) that
  have a depth reading; low means the sensor is blind (too close, glare) and callers should slow.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from qbotd.core.camera import CameraIntrinsics, CameraMount
from qbotd.core.observation import ObstacleReport
from qbotd.perception.settings import VisionSettings

STEP = 8


class ObstacleDetector:
    """Computes an ``ObstacleReport`` from a depth image (uint16 mm, 0 = no reading)."""

    def __init__(
        self, settings: VisionSettings, intrinsics: CameraIntrinsics, mount: CameraMount, robot_radius_m: float
    ) -> None:
        self._s = settings
        self._half_width_m = robot_radius_m + settings.obstacle_margin_m
        vs = np.arange(0, intrinsics.height_px, STEP, dtype=np.float64)
        us = np.arange(0, intrinsics.width_px, STEP, dtype=np.float64)
        a = (us - intrinsics.cx_px) / intrinsics.fx_px
        b = (vs - intrinsics.cy_px) / intrinsics.fy_px
        c, s = math.cos(mount.tilt_rad), math.sin(mount.tilt_rad)
        ones = np.ones((b.size, a.size), np.float32)
        self._kx = ((c - s * b)[:, None] * ones).astype(np.float32)
        self._ky = (-a[None, :] * ones).astype(np.float32)
        self._kz = ((-s - c * b)[:, None] * ones).astype(np.float32)
        self._forward_m = mount.forward_m
        self._height_m = mount.height_m
        half_fov = math.atan(max(intrinsics.cx_px, intrinsics.width_px - 1 - intrinsics.cx_px) / intrinsics.fx_px)
        n = settings.obstacle_sectors
        edges = np.linspace(half_fov, -half_fov, n + 1)
        self._sector_edges = edges
        self.sector_bearings_rad = tuple(float(0.5 * (edges[i] + edges[i + 1])) for i in range(n))
        column_bearing = -np.arctan(a)
        self._sector_of_column = np.clip(
            ((half_fov - column_bearing) / (2 * half_fov) * n).astype(np.intp), 0, n - 1
        )
        self._corridor_columns = np.abs(a) <= self._half_width_m

    def detect(
        self, depth_mm: npt.NDArray[np.uint16] | None, stamp_s: float, exclude: tuple[int, int, int, int] | None = None
    ) -> ObstacleReport:
        """The report for one depth image; ``exclude`` is the target's bbox (x, y, w, h) in pixels."""
        s = self._s
        if depth_mm is None:
            return ObstacleReport(stamp_s, valid_fraction=0.0, sector_range_m=s.obstacle_sector_range_m)
        z = depth_mm[::STEP, ::STEP].astype(np.float32) * np.float32(0.001)
        if exclude is not None:
            x, y, w, h = exclude
            gx, gy = 0.25 * w, 0.25 * h
            r0, r1 = int((y - gy) // STEP), math.ceil((y + h + gy) / STEP)
            c0, c1 = int((x - gx) // STEP), math.ceil((x + w + gx) / STEP)
            z[max(r0, 0) : max(r1, 0), max(c0, 0) : max(c1, 0)] = 0.0
        valid = z > 0
        corridor_cols = valid[:, self._corridor_columns]
        valid_fraction = float(corridor_cols.mean()) if corridor_cols.size else 0.0
        xr = z * self._kx
        xr += np.float32(self._forward_m)
        yr = z * self._ky
        zr = z * self._kz
        zr += np.float32(self._height_m)
        obstacle = (zr >= s.obstacle_floor_margin_m) & (zr <= s.obstacle_max_height_m) & (xr > 0)
        obstacle &= valid
        in_corridor = obstacle & (np.abs(yr) <= self._half_width_m)
        nearest_m, nearest_bearing = math.inf, 0.0
        xs = xr[in_corridor]
        k = s.obstacle_min_points
        if xs.size >= k:
            idx = np.argpartition(xs, k - 1)[k - 1]
            nearest_m = float(xs[idx])
            nearest_bearing = float(math.atan2(float(yr[in_corridor][idx]), nearest_m))
        near = obstacle & (xr * xr + yr * yr <= np.float32(s.obstacle_sector_range_m**2))
        per_column = near.sum(axis=0)
        per_sector = np.bincount(self._sector_of_column, weights=per_column, minlength=s.obstacle_sectors)
        free = tuple(bool(n < k) for n in per_sector)
        return ObstacleReport(
            stamp_s,
            nearest_m=nearest_m,
            nearest_bearing_rad=nearest_bearing,
            sector_bearings_rad=self.sector_bearings_rad,
            sectors_free=free,
            sector_range_m=s.obstacle_sector_range_m,
            valid_fraction=valid_fraction,
        )
