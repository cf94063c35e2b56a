"""What the synthetic Kinect's ray casters share: per-pixel rays, the camera of one frame,
shading, and the labels of what each pixel shows.

A camera's rays are stored in its level frame (forward, left, up) with optical z = 1, so a ray's
parameter at a hit is the Kinect's depth; see :mod:`qbotd.world.render`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import numpy.typing as npt

from qbotd.core.camera import CameraIntrinsics
from qbotd.world.scene import Lighting, Rgb

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]
U16 = npt.NDArray[np.uint16]
BoolA = npt.NDArray[np.bool_]

SKY_RGB: Rgb = (228, 230, 234)
"""What the camera sees where no surface is (above the walls): a bright ceiling."""

# Label values of ``Renderer.render_labels`` (what each pixel shows).
LABEL_NONE = 0
LABEL_FLOOR = 1
LABEL_WALL = 2
LABEL_SPHERE = 1000
"""Sphere i of the scene has label LABEL_SPHERE + i."""
LABEL_CYLINDER = 2000
LABEL_BOX = 3000


def shade_factor(lighting: Lighting, lambert: float | F64) -> float | F64:
    """Brightness multiplier of an albedo: level·(ambient + (1 − ambient)·max(0, cos incidence))."""
    return lighting.level * (lighting.ambient + (1.0 - lighting.ambient) * lambert)


def floor_shade(lighting: Lighting) -> float:
    """Brightness factor of the (horizontal, upward-facing) floor."""
    return float(shade_factor(lighting, max(0.0, light_vector(lighting)[2])))


def light_vector(lighting: Lighting) -> tuple[float, float, float]:
    """Unit vector pointing *towards* the light (world frame)."""
    dx, dy, dz = lighting.direction
    n = math.sqrt(dx * dx + dy * dy + dz * dz) or 1.0
    return -dx / n, -dy / n, -dz / n


@lru_cache(maxsize=256)
def palette(color: Rgb, lighting: Lighting) -> U8:
    """256×1×3 LUT: the colour of an albedo at lambert = i/255 (hue kept, value varies)."""
    factor = np.asarray(shade_factor(lighting, np.arange(256) / 255.0))
    lut = np.clip(np.asarray(color, dtype=np.float64)[None, :] * factor[:, None] + 0.5, 0.0, 255.0)
    out: U8 = lut.astype(np.uint8).reshape(256, 1, 3)
    out.flags.writeable = False
    return out


def constant_rgb(color: Rgb, factor: float) -> tuple[int, int, int]:
    return (
        int(min(255.0, max(0.0, color[0] * factor + 0.5))),
        int(min(255.0, max(0.0, color[1] * factor + 0.5))),
        int(min(255.0, max(0.0, color[2] * factor + 0.5))),
    )


@lru_cache(maxsize=32)
def constant_image(shape: tuple[int, ...], colour: tuple[int, int, int]) -> U8:
    """A read-only image of one colour (source for masked copies)."""
    img = np.empty(shape, dtype=np.uint8)
    img[:] = colour
    img.flags.writeable = False
    return img


class Rays:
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
class CameraFrame:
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
