"""Payload → typed Foxglove message conversions (poses, transforms, logs, images, annotations).

Pure functions, run on a sink's writer thread (never on the producer's).  Annotation mappings, as
producers pass them to ``TelemetrySink.record_image`` (pixels, image coordinates, u right, v down):

- ``{"kind": "circle", "u_px", "v_px", "radius_px", "color"?: (r, g, b), "label"?: str}``
  (``kind`` may be omitted for a circle)
- ``{"kind": "points" | "polygon" | "line", "points_px": [(u, v), …], "color"?}``
- ``{"kind": "text", "u_px", "v_px", "text", "color"?}``

:func:`target_annotations` builds them from a ``TargetObservation``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from foxglove.messages import (
    CircleAnnotation,
    Color,
    CompressedImage,
    FrameTransform,
    ImageAnnotations,
    Log,
    LogLevel,
    Point2,
    PointsAnnotation,
    PointsAnnotationType,
    Pose,
    PoseInFrame,
    Quaternion,
    TextAnnotation,
    Timestamp,
    Vector3,
)

from qbotd.core.observation import TargetObservation

ImageFormat = Literal["jpeg", "png"]
WORLD_FRAME = "world"


def stamp_ns(stamp_s: float) -> int:
    """Seconds on the run's clock → MCAP log time in ns (clamped at 0: MCAP times are unsigned)."""
    if not math.isfinite(stamp_s) or stamp_s <= 0.0:
        return 0
    return int(round(stamp_s * 1e9))


def timestamp(stamp_s: float) -> Timestamp:
    ns = stamp_ns(stamp_s)
    return Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def yaw_quaternion(theta_rad: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(theta_rad / 2.0), w=math.cos(theta_rad / 2.0))


def _float(payload: Mapping[str, Any], key: str, default: float = 0.0) -> float:
    try:
        value = float(payload.get(key, default))
    except (TypeError, ValueError):
        return default
    return value if math.isfinite(value) else default


def pose_messages(robot_id: str, stamp_s: float, payload: Mapping[str, Any]) -> tuple[PoseInFrame, FrameTransform]:
    """A ``pose`` payload (x_m, y_m, theta_rad, frame_id) as a PoseInFrame and the transform
    ``frame_id`` → ``<robot_id>/base_link`` that the 3D panel uses to place the robot."""
    frame = str(payload.get("frame_id") or WORLD_FRAME)
    x, y, theta = _float(payload, "x_m"), _float(payload, "y_m"), _float(payload, "theta_rad")
    stamp = timestamp(stamp_s)
    quat = yaw_quaternion(theta)
    pose = PoseInFrame(
        timestamp=stamp, frame_id=frame, pose=Pose(position=Vector3(x=x, y=y, z=0.0), orientation=quat)
    )
    transform = FrameTransform(
        timestamp=stamp,
        parent_frame_id=frame,
        child_frame_id=f"{robot_id}/base_link",
        translation=Vector3(x=x, y=y, z=0.0),
        rotation=quat,
    )
    return pose, transform


_LOG_LEVELS = {
    "debug": LogLevel.Debug,
    "info": LogLevel.Info,
    "warning": LogLevel.Warning,
    "warn": LogLevel.Warning,
    "error": LogLevel.Error,
    "critical": LogLevel.Fatal,
    "fatal": LogLevel.Fatal,
}


def log_message(stamp_s: float, payload: Mapping[str, Any]) -> Log:
    """A ``log`` payload (level, event, component, other keys) as a foxglove.Log line."""
    extras = " ".join(
        f"{k}={v}" for k, v in payload.items() if k not in ("level", "event", "component", "timestamp")
    )
    event = str(payload.get("event", ""))
    return Log(
        timestamp=timestamp(stamp_s),
        level=_LOG_LEVELS.get(str(payload.get("level", "")).lower(), LogLevel.Unknown),
        message=f"{event} {extras}".strip(),
        name=str(payload.get("component", "")),
    )


def _color(value: Any, default: tuple[int, int, int]) -> Color:
    try:
        r, g, b = (float(c) for c in value)
    except (TypeError, ValueError):
        r, g, b = default
    return Color(r=r / 255.0, g=g / 255.0, b=b / 255.0, a=1.0)


def image_annotations(stamp_s: float, annotations: Sequence[Mapping[str, Any]]) -> ImageAnnotations:
    """The overlay mappings (see module doc) as foxglove.ImageAnnotations; malformed items are skipped."""
    stamp = timestamp(stamp_s)
    circles: list[CircleAnnotation] = []
    points: list[PointsAnnotation] = []
    texts: list[TextAnnotation] = []
    kinds = {
        "points": PointsAnnotationType.Points,
        "polygon": PointsAnnotationType.LineLoop,
        "line": PointsAnnotationType.LineStrip,
    }
    for item in annotations:
        kind = item.get("kind") or ("circle" if "radius_px" in item else None)
        color = _color(item.get("color"), (0, 255, 0))
        try:
            if kind == "circle":
                u, v, r = float(item["u_px"]), float(item["v_px"]), float(item["radius_px"])
                if not all(math.isfinite(c) for c in (u, v, r)):
                    continue
                circles.append(
                    CircleAnnotation(
                        timestamp=stamp, position=Point2(x=u, y=v), diameter=2.0 * r, thickness=2.0,
                        outline_color=color, fill_color=Color(r=0.0, g=0.0, b=0.0, a=0.0),
                    )
                )
                if item.get("label"):
                    texts.append(_text(stamp, u + r, v - r, str(item["label"]), color))
            elif kind in kinds:
                pts = [Point2(x=float(p[0]), y=float(p[1])) for p in item["points_px"]]
                points.append(
                    PointsAnnotation(timestamp=stamp, type=kinds[kind], points=pts, outline_color=color, thickness=2.0)
                )
            elif kind == "text":
                texts.append(_text(stamp, float(item["u_px"]), float(item["v_px"]), str(item["text"]), color))
        except (KeyError, TypeError, ValueError, IndexError):
            continue
    return ImageAnnotations(circles=circles, points=points, texts=texts)


def _text(stamp: Timestamp, u: float, v: float, text: str, color: Color) -> TextAnnotation:
    return TextAnnotation(
        timestamp=stamp, position=Point2(x=u, y=v), text=text, font_size=14.0, text_color=color,
        background_color=Color(r=0.0, g=0.0, b=0.0, a=0.5),
    )


def target_annotations(obs: TargetObservation) -> list[dict[str, Any]]:
    """The detection overlay for one observation: the detected circle with its range, or the
    reason nothing was found."""
    if obs.detected and math.isfinite(obs.u_px) and math.isfinite(obs.v_px):
        label = f"{obs.range_m:.2f} m" if math.isfinite(obs.range_m) else "no depth"
        radius = obs.radius_px if math.isfinite(obs.radius_px) else 5.0
        return [{"kind": "circle", "u_px": obs.u_px, "v_px": obs.v_px, "radius_px": radius, "label": label}]
    return [{"kind": "text", "u_px": 10.0, "v_px": 20.0, "text": obs.reason or "no target", "color": (255, 80, 80)}]


def encode_rgb(rgb: npt.NDArray[np.uint8], fmt: ImageFormat, jpeg_quality: int = 90) -> bytes:
    """An H×W×3 RGB frame as JPEG or PNG bytes (OpenCV wants BGR)."""
    import cv2

    bgr = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)
    params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if fmt == "jpeg" else [cv2.IMWRITE_PNG_COMPRESSION, 1]
    ok, buf = cv2.imencode(".jpg" if fmt == "jpeg" else ".png", bgr, params)
    if not ok:
        raise ValueError("image encoding failed")
    return bytes(buf.tobytes())


def encode_depth(depth_mm: npt.NDArray[np.uint16]) -> bytes:
    """A depth image (uint16 millimetres, 0 = no reading) as a lossless 16-bit PNG."""
    import cv2

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(depth_mm, dtype=np.uint16), [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise ValueError("depth encoding failed")
    return bytes(buf.tobytes())


def compressed_image(stamp_s: float, frame_id: str, data: bytes, fmt: str) -> CompressedImage:
    return CompressedImage(timestamp=timestamp(stamp_s), frame_id=frame_id, data=data, format=fmt)
