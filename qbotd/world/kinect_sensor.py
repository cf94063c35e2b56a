"""The synthetic Kinect's sensor model: what turns ideal depth and colour into what a Kinect v1
delivers — range limits, depth noise (quadratic or on the 11-bit disparity, the one disparity model
of :mod:`qbotd.codecs.kinect`), projector shadows, edge holes, dropouts, RGB noise and motion blur.

Kinect artefacts arise only at object silhouettes, so they are computed only inside the boxes of
the objects drawn; Gaussian noise comes from a seeded pool drawn once, sliced at a random offset
each frame (same seed and the same sequence of calls → identical frames).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Literal

import cv2
import numpy as np

from qbotd.codecs.kinect import RAW_OFFSET, RAW_SLOPE
from qbotd.core.camera import CameraIntrinsics
from qbotd.world.raycast import F32, U8, U16, BoolA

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


@lru_cache(maxsize=8)
def normal_pool(seed: int, size: int) -> F32:
    """A seeded pool of standard normals (shared by renderers with the same seed)."""
    pool = np.random.default_rng([seed, 0x4B1]).standard_normal(size, dtype=np.float32)
    pool.flags.writeable = False
    return pool


@lru_cache(maxsize=8)
def rgb_noise_pool(seed: int, size: int, sigma: float) -> tuple[U8, U8]:
    """Seeded Gaussian RGB noise, split in a positive and a negative uint8 part (cv2 saturates)."""
    noise = np.rint(np.random.default_rng([seed, 0x4B2]).normal(0.0, sigma, size))
    pos = np.clip(noise, 0, 255).astype(np.uint8)
    neg = np.clip(-noise, 0, 255).astype(np.uint8)
    pos.flags.writeable = False
    neg.flags.writeable = False
    return pos, neg


POOL_SLACK = 1 << 16


class KinectSensor:
    """One camera's sensor: its noise settings and seeded noise streams."""

    def __init__(self, intrinsics: CameraIntrinsics, noise: KinectNoise, seed: int) -> None:
        self.intrinsics = intrinsics
        self.noise = noise
        self._rng = np.random.default_rng([seed, 0x4B0])
        n = intrinsics.width_px * intrinsics.height_px
        self._npool = normal_pool(seed, n + POOL_SLACK)
        # depth noise pre-scaled by its σ (metres per m², or disparity units): one multiply less a frame
        sigma = noise.depth_sigma_mm_per_m2 * 1e-3
        self._zpool = self._npool * np.float32(sigma / -RAW_SLOPE if noise.depth_model == "disparity" else sigma)
        self._rgb_pool: tuple[U8, U8] | None = None
        if noise.rgb_sigma > 0:
            self._rgb_pool = rgb_noise_pool(seed, 3 * n + 3 * POOL_SLACK, noise.rgb_sigma)

    def pool_slice(self, n: int, pool: F32 | None = None) -> F32:
        """n seeded standard normals (or values of ``pool``) at a random offset."""
        src = self._npool if pool is None else pool
        off = int(self._rng.integers(0, src.size - n + 1))
        return src[off : off + n]

    def depth(self, z: F32, boxes: list[tuple[int, int, int, int]]) -> U16:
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
                    u = self.pool_slice(blk.size).reshape(blk.shape)
                    holes.append((region, _silhouette(blk, nz.edge_jump_fraction) & (u < edge_q)))
            for region, mask in holes:
                z[region][mask] = 0.0
        # Nothing (inf) and truth far beyond the range → 0 before noise (inf·noise would be NaN).
        cv2.threshold(z, 1.25 * nz.max_range_m, 0.0, cv2.THRESH_TOZERO_INV, dst=z)
        if nz.depth_model == "quadratic" and nz.depth_sigma_mm_per_m2 > 0:
            n = self.pool_slice(z.size, self._zpool).reshape(z.shape)
            cv2.accumulateProduct(cv2.multiply(z, n), z, z)  # z += (σ·N(0,1)·z)·z
        elif nz.depth_model == "disparity" and nz.depth_sigma_mm_per_m2 > 0:
            # Gaussian noise on the 11-bit disparity, then whole disparity steps
            n = self.pool_slice(z.size, self._zpool).reshape(z.shape)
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
            u = self.pool_slice(z.size).reshape(z.shape)
            z[u < np.float32(_normal_quantile(nz.dropout_probability))] = 0.0
        # Range limits on the measured value.
        lo = np.nextafter(np.float32(nz.min_range_m), np.float32(0.0))
        cv2.threshold(z, float(lo), 0.0, cv2.THRESH_TOZERO, dst=z)
        cv2.threshold(z, nz.max_range_m, 0.0, cv2.THRESH_TOZERO_INV, dst=z)
        out = cv2.multiply(z, 1000.0, dtype=cv2.CV_16U)  # rounds to whole millimetres
        return np.asarray(out, dtype=np.uint16)

    def rgb(self, rgb: U8, yaw_rate_radps: float) -> None:
        """Motion blur (if enabled) and Gaussian noise, in place."""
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
