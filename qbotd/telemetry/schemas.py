"""JSON schemas of the qbotd-specific channels, and JSON encoding of payloads.

Typed Foxglove messages (poses, transforms, images, annotations, scene entities, logs) are
protobuf-encoded by foxglove-sdk; everything else the producers record (wheel commands, modes,
observations, estimates, obstacle reports, mesh health, safety events, world ground truth) is
recorded as JSON with the JSON schema below, so Foxglove's Plot and Raw Message panels understand
the fields and the offline tools (``qbotd plot``, ``qbotd replay``) read them with a plain
``json.loads``.  Non-finite floats (NaN = "no reading", inf = "free corridor") become ``null``:
JSON has no NaN.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from typing import Any

from qbotd.core.jsonsafe import finite_json
from qbotd.telemetry import sink

_NUM: dict[str, Any] = {"type": ["number", "null"]}
_STR: dict[str, Any] = {"type": "string"}
_BOOL: dict[str, Any] = {"type": "boolean"}


def _obj(title: str, description: str, **props: dict[str, Any]) -> dict[str, Any]:
    return {"title": title, "description": description, "type": "object", "properties": props}


SCHEMAS: dict[str, dict[str, Any]] = {
    sink.WHEEL_COMMAND: _obj(
        "qbotd.WheelCommand",
        "Body and wheel speeds sent to the base",
        linear_mps=_NUM, angular_radps=_NUM, left_mps=_NUM, right_mps=_NUM, saturated=_BOOL,
    ),
    sink.MODE: _obj("qbotd.ModeChange", "A mode transition and its cause", mode=_STR, previous=_STR, cause=_STR),
    sink.TARGET: _obj(
        "qbotd.TargetObservation",
        "The target as seen in one frame (robot frame, REP-103)",
        detected=_BOOL, stamp_s=_NUM, processing_ms=_NUM, u_px=_NUM, v_px=_NUM, radius_px=_NUM,
        bearing_rad=_NUM, range_m=_NUM, x_m=_NUM, y_m=_NUM, confidence=_NUM, reason=_STR,
    ),
    sink.ESTIMATE: _obj(
        "qbotd.TargetEstimate",
        "Fused target estimate in the world frame",
        x_m=_NUM, y_m=_NUM, vx_mps=_NUM, vy_mps=_NUM, std_m=_NUM, sources={"type": "array"},
    ),
    sink.OBSTACLES: _obj(
        "qbotd.ObstacleReport",
        "Nearest obstacle in the driving corridor and free sectors",
        stamp_s=_NUM, nearest_m=_NUM, nearest_bearing_rad=_NUM, sector_bearings_rad={"type": "array"},
        sectors_free={"type": "array"}, sector_range_m=_NUM, valid_fraction=_NUM,
    ),
    sink.MESH: _obj(
        "qbotd.MeshHealth", "Peer links", peers={"type": "array"}, lost={"type": "array"},
        dropped=_NUM, latency_ms=_NUM,
    ),
    sink.SAFETY: _obj("qbotd.SafetyEvent", "Active safety sensors", active={"type": "array"}),
}

GENERIC_SCHEMA: dict[str, Any] = {"title": "qbotd.Record", "type": "object"}


def schema_for(topic: str) -> dict[str, Any]:
    """The JSON schema of a JSON channel (generic for ``/world/…`` and unknown suffixes)."""
    suffix = topic.rsplit("/", 1)[-1]
    if topic.startswith("/world/"):
        return {"title": f"qbotd.World.{suffix}", "type": "object"}
    return SCHEMAS.get(suffix, GENERIC_SCHEMA)


def _default(value: Any) -> Any:
    """json.dumps fallback: numpy scalars/arrays, dataclasses, sets."""
    if hasattr(value, "tolist"):
        return value.tolist()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    if isinstance(value, (set, frozenset)):
        return sorted(value)
    return str(value)


def encode_json(payload: Mapping[str, Any]) -> bytes:
    """Compact JSON; NaN/inf → null (first try the fast path, sanitise only when needed)."""
    try:
        return json.dumps(payload, allow_nan=False, separators=(",", ":"), default=_default).encode()
    except ValueError:
        cleaned = finite_json(json.loads(json.dumps(payload, default=_default)))
        return json.dumps(cleaned, separators=(",", ":")).encode()


def payload_of(obj: Any) -> dict[str, Any]:
    """A dataclass (e.g. ``TargetObservation``) as a payload dict for ``TelemetrySink.record``."""
    return dataclasses.asdict(obj)
