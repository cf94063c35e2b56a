"""A realistic, seeded telemetry stream: a fleet encircling a moving ball, as the daemon and the
simulator publish it.  Drives the recorder benchmark (``qbotd bench record``) and the tests.

Per robot and control step (``rate_hz``): pose, wheel command; per camera frame (``frame_hz``): the
RGB-D frame (a yellow ball rendered at the geometrically right size and depth on a textured
floor), the target observation (from ``perceive`` — e.g. the real vision pipeline — or from the
geometry), the obstacle report; the fused estimate at 10 Hz; mesh health and a log line at 1 Hz;
mode changes (detection → tracking → encircle); ``/world/target`` every step and ``/world/scene``
once.  Robots sit on the encirclement circle, evenly spaced with seeded jitter, facing the ball.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from qbotd.core.camera import CameraIntrinsics
from qbotd.core.observation import TargetObservation
from qbotd.core.robot import RgbdFrame
from qbotd.telemetry import sink
from qbotd.telemetry.convert import target_annotations
from qbotd.telemetry.scene3d import scene_payload
from qbotd.world.scene import CircularChamber, Scene

BALL_RADIUS_M = 0.12
Perceive = Callable[[RgbdFrame], TargetObservation]


def render_ball_frame(
    u_px: float,
    v_px: float,
    range_m: float,
    intrinsics: CameraIntrinsics = CameraIntrinsics(),
    seed: int = 0,
) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint16]]:
    """An RGB-D frame with a yellow ball of radius 0.12 m centred at (u, v), ``range_m`` away:
    shaded sphere, noisy floor texture, depth of the sphere's surface and a 3 m back wall."""
    rng = np.random.default_rng(seed)
    h, w = intrinsics.height_px, intrinsics.width_px
    base = np.array([110, 100, 92], dtype=np.int16)
    noise = rng.integers(-12, 13, size=(h, w, 1), dtype=np.int16)
    rgb = np.clip(base + noise, 0, 255).astype(np.uint8)
    depth = np.full((h, w), 3000, dtype=np.uint16)
    depth[rng.random((h, w)) < 0.03] = 0
    radius_px = intrinsics.fx_px * BALL_RADIUS_M / math.sqrt(max(range_m**2 - BALL_RADIUS_M**2, 1e-6))
    vv, uu = np.mgrid[0:h, 0:w]
    rho2 = ((uu - u_px) ** 2 + (vv - v_px) ** 2) / (radius_px**2)
    disc = rho2 <= 1.0
    shade = np.sqrt(np.clip(1.0 - rho2[disc], 0.0, 1.0))
    yellow = np.array([235, 200, 30], dtype=np.float64)
    rgb[disc] = np.clip(yellow * (0.55 + 0.45 * shade)[:, None], 0, 255).astype(np.uint8)
    depth[disc] = np.clip((range_m - BALL_RADIUS_M * shade) * 1000.0, 1, 65535).astype(np.uint16)
    return rgb, depth


@dataclass(frozen=True, slots=True)
class WorkloadStats:
    steps: int
    records: int
    frames: int
    detections: int


class FleetWorkload:
    """See module doc.  ``robots`` robots named qbot1…, chamber of radius 2.5 m at the origin."""

    def __init__(
        self,
        robots: int = 2,
        standoff_m: float = 0.8,
        seed: int = 0,
        intrinsics: CameraIntrinsics = CameraIntrinsics(),
        frame_pool: int = 0,
    ) -> None:
        """``frame_pool`` > 0 renders that many frames once and reuses them (the benchmark does,
        so rendering — ~12 ms a frame — does not compete with the recorder for the CPU)."""
        self.robot_ids = [f"qbot{i + 1}" for i in range(robots)]
        self.standoff_m = standoff_m
        self.intrinsics = intrinsics
        self.rng = np.random.default_rng(seed)
        self.seed = seed
        self.scene = Scene(chamber=CircularChamber(0.0, 0.0, 2.5))
        self._pool = [
            render_ball_frame(intrinsics.cx_px + 20.0 * (i - frame_pool / 2), intrinsics.cy_px + 40, standoff_m, intrinsics, seed=seed + i)
            for i in range(frame_pool)
        ]

    def target_at(self, t_s: float) -> tuple[float, float]:
        return 0.4 * math.cos(0.05 * t_s), 0.4 * math.sin(0.05 * t_s)

    def pose_at(self, index: int, t_s: float) -> tuple[float, float, float]:
        tx, ty = self.target_at(t_s)
        phase = 2 * math.pi * index / len(self.robot_ids) + 0.1 * t_s
        x, y = tx + self.standoff_m * math.cos(phase), ty + self.standoff_m * math.sin(phase)
        return x, y, math.atan2(ty - y, tx - x)

    def run(
        self,
        out: sink.TelemetrySink,
        duration_s: float,
        *,
        rate_hz: float = 30.0,
        frame_hz: float = 15.0,
        perceive: Perceive | None = None,
        images: bool = True,
        on_step: Callable[[float], object] | None = None,
    ) -> WorkloadStats:
        steps = int(round(duration_s * rate_hz))
        frame_every = max(1, int(round(rate_hz / frame_hz)))
        records = frames = detections = 0
        out.record("/world/scene", 0.0, scene_payload(self.scene))
        for rid in self.robot_ids:
            out.record(sink.topic(rid, sink.MODE), 0.0, {"mode": "detection", "previous": "", "cause": "startup"})
        prev: dict[str, tuple[float, float, float]] = {}
        for k in range(steps):
            t = k / rate_hz
            tx, ty = self.target_at(t)
            out.record("/world/target", t, {"x_m": tx, "y_m": ty, "z_m": BALL_RADIUS_M, "radius_m": BALL_RADIUS_M})
            records += 1
            for i, rid in enumerate(self.robot_ids):
                x, y, th = self.pose_at(i, t)
                x += float(self.rng.normal(0, 0.005))
                y += float(self.rng.normal(0, 0.005))
                out.record(sink.topic(rid, sink.POSE), t, {"x_m": x, "y_m": y, "theta_rad": th, "frame_id": "world"})
                px, py, pth = prev.get(rid, (x, y, th))
                v = math.hypot(x - px, y - py) * rate_hz
                w = math.remainder(th - pth, 2 * math.pi) * rate_hz
                prev[rid] = (x, y, th)
                half = 0.235 / 2
                out.record(sink.topic(rid, sink.WHEEL_COMMAND), t, {"linear_mps": v, "angular_radps": w, "left_mps": v - w * half, "right_mps": v + w * half, "saturated": False})
                records += 2
                if k == int(2 * rate_hz):
                    out.record(sink.topic(rid, sink.MODE), t, {"mode": "tracking", "previous": "detection", "cause": "target seen"})
                if k == int(5 * rate_hz):
                    out.record(sink.topic(rid, sink.MODE), t, {"mode": "encircle", "previous": "tracking", "cause": "standoff reached"})
                if k % frame_every == 0:
                    frames += 1
                    obs = self._frame(out, rid, t, k, perceive, images)
                    detections += int(obs.detected)
                    records += 2
                if k % max(1, int(rate_hz / 10)) == 0:
                    out.record(sink.topic(rid, sink.ESTIMATE), t, {"x_m": tx + float(self.rng.normal(0, 0.02)), "y_m": ty + float(self.rng.normal(0, 0.02)), "vx_mps": 0.0, "vy_mps": 0.0, "std_m": 0.03, "sources": self.robot_ids})
                    records += 1
                if k % int(rate_hz) == 0:
                    out.record(sink.topic(rid, sink.MESH), t, {"peers": [r for r in self.robot_ids if r != rid], "lost": [], "dropped": 0, "latency_ms": 2.5})
                    out.record(sink.topic(rid, sink.LOG), t, {"level": "info", "event": "heartbeat", "component": "daemon", "step": k})
                    records += 2
            if on_step is not None:
                on_step(t)
        return WorkloadStats(steps, records, frames, detections)

    def _frame(self, out: sink.TelemetrySink, rid: str, t: float, k: int, perceive: Perceive | None, images: bool) -> TargetObservation:
        intr = self.intrinsics
        u = intr.cx_px + float(self.rng.normal(0, 25))
        v = intr.cy_px + 40 + float(self.rng.normal(0, 5))
        rng_m = self.standoff_m + float(self.rng.normal(0, 0.03))
        rgb: Any = None
        depth: Any = None
        if self._pool and perceive is None:
            rgb, depth = self._pool[k % len(self._pool)]
        elif images or perceive is not None:
            rgb, depth = render_ball_frame(u, v, rng_m, intr, seed=self.seed * 100_003 + k)
        if perceive is not None:
            obs = perceive(RgbdFrame(rgb, depth, t, k, intr))
        else:
            bearing = intr.bearing_rad(u)
            obs = TargetObservation(True, t, 4.0, u, v, intr.fx_px * BALL_RADIUS_M / rng_m, bearing, rng_m, rng_m * math.cos(bearing), rng_m * math.sin(bearing), 0.9)
        out.record(sink.topic(rid, sink.TARGET), t, asdict(obs))
        out.record(sink.topic(rid, sink.OBSTACLES), t, {"stamp_s": t, "nearest_m": math.inf, "nearest_bearing_rad": 0.0, "sector_bearings_rad": [0.4, 0.0, -0.4], "sectors_free": [True, True, True], "sector_range_m": 1.0, "valid_fraction": 0.97})
        if images:
            out.record_image(sink.topic(rid, sink.IMAGE), t, rgb, target_annotations(obs), depth_mm=depth)
        return obs
