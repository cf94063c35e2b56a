"""The floor plane in a depth image (RANSAC): where the camera really is — its height and pitch.

``qbotd calibrate camera`` measures the camera mount this way instead of trusting the numbers typed
into robot.toml; the obstacle detector's floor removal and every range-to-position conversion use
them.  Points are the depth image back-projected with the pinhole model (optical frame: x right,
y down, z forward).  A plane ``n·p + d = 0`` with ``n`` the floor's *up* normal gives, with the
mount convention of :mod:`qbotd.camera_model` (up = (0, −cos t, −sin t) for a camera pitched down
by t): height = d, tilt = atan2(−n_z, −n_y).  Hypotheses are drawn from three random points; only
planes within ``max_normal_deviation_rad`` of the expected up (from the configured mount) count,
so a wall is never taken for the floor.  The winner is refined by least squares (SVD) on its
inliers.  Pure numpy; seeded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from qbotd.core.camera import CameraIntrinsics, CameraMount
from qbotd.core.errors import QbotdError


class FloorNotFound(QbotdError, ValueError):
    """Not enough floor in view to fit a plane (too few valid depth pixels or inliers)."""


@dataclass(frozen=True, slots=True)
class FloorFit:
    height_m: float
    tilt_rad: float
    inliers: int
    points: int
    rms_m: float
    """RMS distance of the inliers to the plane."""


def back_project(depth_mm: npt.NDArray[np.uint16], intr: CameraIntrinsics, stride: int = 4) -> npt.NDArray[np.float64]:
    """Valid depth pixels (every ``stride``-th row and column) as N×3 optical-frame points, m."""
    sub = depth_mm[::stride, ::stride].astype(np.float64) / 1000.0
    v, u = np.nonzero(sub > 0.0)
    z = sub[v, u]
    sx = depth_mm.shape[1] / intr.width_px
    sy = depth_mm.shape[0] / intr.height_px
    x = (u * stride / sx - intr.cx_px) * z / intr.fx_px
    y = (v * stride / sy - intr.cy_px) * z / intr.fy_px
    return np.column_stack([x, y, z])


def _plane(points: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.float64], float]:
    """Least-squares plane through ``points``: unit normal with n_y < 0 (up), offset d."""
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    n = vt[-1]
    if n[1] > 0.0:
        n = -n
    return n, float(-n @ centre)


def fit_floor(
    depth_mm: npt.NDArray[np.uint16],
    intr: CameraIntrinsics,
    expected: CameraMount,
    *,
    seed: int = 0,
    iterations: int = 300,
    threshold_m: float = 0.01,
    max_normal_deviation_rad: float = math.radians(20.0),
    min_inliers: int = 200,
) -> FloorFit:
    """Fit the floor plane (see the module docstring); ``FloorNotFound`` if there is too little floor."""
    points = back_project(depth_mm, intr)
    if len(points) < max(3, min_inliers):
        raise FloorNotFound(f"only {len(points)} valid depth points (need {min_inliers})")
    up = np.array([0.0, -math.cos(expected.tilt_rad), -math.sin(expected.tilt_rad)])
    rng = np.random.default_rng(seed)
    best: npt.NDArray[np.bool_] | None = None
    best_count = 0
    cos_max = math.cos(max_normal_deviation_rad)
    for _ in range(iterations):
        a, b, c = points[rng.choice(len(points), 3, replace=False)]
        n = np.cross(b - a, c - a)
        norm = float(np.linalg.norm(n))
        if norm < 1e-9:
            continue
        n /= norm
        if n @ up < 0.0:
            n = -n
        if n @ up < cos_max:
            continue
        inliers = np.abs(points @ n - n @ a) < threshold_m
        count = int(inliers.sum())
        if count > best_count:
            best, best_count = inliers, count
    if best is None or best_count < min_inliers:
        raise FloorNotFound(f"no floor plane with {min_inliers} points within {threshold_m * 100:.0f} cm (best {best_count})")
    n, d = _plane(points[best])
    refined = np.abs(points @ n + d) < threshold_m
    n, d = _plane(points[refined])
    residual = points[refined] @ n + d
    return FloorFit(
        height_m=d,
        tilt_rad=math.atan2(-n[2], -n[1]),
        inliers=int(refined.sum()),
        points=len(points),
        rms_m=float(np.sqrt(np.mean(residual**2))),
    )
