"""Re-run the vision pipeline on a recording's camera frames and compare with what was recorded.

The way to tune thresholds offline: record with ``--record-image-format png`` (lossless RGB; depth
is always a 16-bit PNG on ``<image topic>/depth``), then ``qbotd replay run.mcap --calibration
new.toml``.  Each frame on ``/<robot>/image`` is decoded, paired with its depth image (same log
time) and with the recorded ``/<robot>/target`` observation of the same frame (recorded at the
same log time, or whose ``stamp_s`` is the frame's stamp; the nearest within ``tolerance_s``), run
through ``VisionPipeline.process`` and classified:

- ``same``: both detected (centroid within ``shift_px``) or both not;
- ``shifted``: both detected, centroid moved more than ``shift_px``;
- ``added`` / ``lost``: detected now but not then / then but not now.

JPEG frames differ slightly from what the camera delivered, so expect sub-pixel shifts there.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from qbotd.core.camera import CameraIntrinsics
from qbotd.core.observation import Perception, TargetObservation
from qbotd.core.robot import RgbdFrame
from qbotd.telemetry import sink
from qbotd.telemetry.protowire import WireError, decode_compressed_image
from qbotd.telemetry.reading import Recording


class Pipeline(Protocol):
    def process(self, frame: RgbdFrame) -> Perception: ...


@dataclass(frozen=True, slots=True)
class FrameDiff:
    robot: str
    stamp_s: float
    kind: str
    """same, shifted, added, lost, error, unmatched."""
    recorded_uv: tuple[float, float] | None = None
    replayed_uv: tuple[float, float] | None = None
    shift_px: float | None = None
    range_change_m: float | None = None
    detail: str = ""


@dataclass
class ReplayReport:
    frames: int = 0
    compared: int = 0
    same: int = 0
    shifted: int = 0
    added: int = 0
    lost: int = 0
    errors: int = 0
    unmatched: int = 0
    """Frames with no recorded observation to compare with (still run; counted, not classified)."""
    missing_depth: int = 0
    max_shift_px: float = 0.0
    mean_shift_px: float = 0.0
    image_formats: list[str] = field(default_factory=list)
    diffs: list[FrameDiff] = field(default_factory=list)
    """Every frame that is not ``same``."""

    @property
    def differs(self) -> bool:
        return bool(self.shifted or self.added or self.lost)

    def as_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["differs"] = self.differs
        return out


def _decode(data: bytes, flags: int) -> npt.NDArray[Any] | None:
    import cv2

    img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    return None if img is None else np.asarray(img)


def _finite(v: Any) -> float | None:
    return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else None


def replay(
    rec: Recording,
    pipeline: Pipeline,
    intrinsics: CameraIntrinsics,
    *,
    robots: list[str] | None = None,
    shift_px: float = 1.0,
    tolerance_s: float = 0.02,
) -> ReplayReport:
    """Run ``pipeline`` over every recorded frame (see module doc)."""
    import cv2

    report = ReplayReport()
    shifts: list[float] = []
    for rid in robots or rec.robots():
        image_topic = sink.topic(rid, sink.IMAGE)
        depth_by_time = {m.log_time_ns: m for m in rec.on(f"{image_topic}/depth")}
        observations = rec.json_on(sink.topic(rid, sink.TARGET))
        for seq, msg in enumerate(rec.on(image_topic)):
            report.frames += 1
            try:
                image = decode_compressed_image(msg.data)
            except WireError as exc:
                report.errors += 1
                report.diffs.append(FrameDiff(rid, msg.stamp_s, "error", detail=str(exc)))
                continue
            if image.format not in report.image_formats:
                report.image_formats.append(image.format)
            bgr = _decode(image.data, cv2.IMREAD_COLOR)
            if bgr is None:
                report.errors += 1
                report.diffs.append(FrameDiff(rid, msg.stamp_s, "error", detail="undecodable image"))
                continue
            rgb = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), dtype=np.uint8)
            depth_msg = depth_by_time.get(msg.log_time_ns)
            depth = None
            if depth_msg is not None:
                depth = _decode(decode_compressed_image(depth_msg.data).data, cv2.IMREAD_UNCHANGED)
            if depth is None or depth.dtype != np.uint16 or depth.shape != rgb.shape[:2]:
                report.missing_depth += 1
                depth = np.zeros((0, 0), np.uint16)  # size 0 = "no depth image" to the pipeline
            stamp = image.stamp_s
            try:
                replayed = pipeline.process(RgbdFrame(rgb, depth, stamp, seq, intrinsics)).target
            except Exception as exc:  # noqa: BLE001 - FrameError and friends: report, go on
                report.errors += 1
                report.diffs.append(FrameDiff(rid, stamp, "error", detail=f"{type(exc).__name__}: {exc}"))
                continue
            recorded = _match(observations, stamp, tolerance_s)
            if recorded is None:
                report.unmatched += 1
                report.diffs.append(FrameDiff(rid, stamp, "unmatched", detail="no recorded observation"))
                continue
            report.compared += 1
            diff = _classify(rid, stamp, recorded, replayed, shift_px)
            if diff.shift_px is not None:
                shifts.append(diff.shift_px)
            setattr(report, diff.kind, getattr(report, diff.kind) + 1)
            if diff.kind != "same":
                report.diffs.append(diff)
    if shifts:
        report.max_shift_px = max(shifts)
        report.mean_shift_px = sum(shifts) / len(shifts)
    return report


def _match(observations: list[tuple[float, dict[str, Any]]], stamp_s: float, tolerance_s: float) -> dict[str, Any] | None:
    best: dict[str, Any] | None = None
    best_dt = tolerance_s
    for log_s, payload in observations:
        # the daemon records a frame's observation and image at the same instant (log time);
        # a producer that stamps images with the frame's own time matches the payload's stamp_s
        frame_s = _finite(payload.get("stamp_s"))
        dt = min(abs(log_s - stamp_s), abs(frame_s - stamp_s) if frame_s is not None else math.inf)
        if dt <= best_dt:
            best, best_dt = payload, dt
    return best


def _classify(rid: str, stamp: float, recorded: dict[str, Any], now: TargetObservation, shift_px: float) -> FrameDiff:
    detected, u, v, range_m = now.detected, now.u_px, now.v_px, now.range_m
    was = bool(recorded.get("detected"))
    ru, rv = _finite(recorded.get("u_px")), _finite(recorded.get("v_px"))
    rec_uv = (ru, rv) if was and ru is not None and rv is not None else None
    new_uv = (u, v) if detected and math.isfinite(u) and math.isfinite(v) else None
    if was and detected and rec_uv is not None and new_uv is not None:
        shift = math.hypot(new_uv[0] - rec_uv[0], new_uv[1] - rec_uv[1])
        old_range = _finite(recorded.get("range_m"))
        dr = range_m - old_range if old_range is not None and math.isfinite(range_m) else None
        kind = "shifted" if shift > shift_px else "same"
        return FrameDiff(rid, stamp, kind, rec_uv, new_uv, shift, dr)
    if was and not detected:
        return FrameDiff(rid, stamp, "lost", rec_uv, None, detail=now.reason)
    if detected and not was:
        return FrameDiff(rid, stamp, "added", None, new_uv, detail=f"recorded: {recorded.get('reason', '')}")
    return FrameDiff(rid, stamp, "same")
