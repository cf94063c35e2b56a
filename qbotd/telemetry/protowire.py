"""A minimal Protocol Buffers wire-format decoder for reading recordings without ``protobuf``.

foxglove-sdk writes its typed messages (``foxglove.PoseInFrame``, ``foxglove.CompressedImage``, …)
protobuf-encoded.  The offline tools (plot, replay) read recordings with the independent ``mcap``
reader and need only a handful of fields, so instead of depending on ``protobuf`` this module
decodes the wire format generically (field number → list of raw values) and offers typed
accessors for the few messages we read back.  Field numbers are those of the published
``foxglove`` .proto files (checked against the SDK's own ``encode()`` in the tests).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from qbotd.core.errors import QbotdError

Fields = dict[int, list[int | bytes]]


class WireError(QbotdError, ValueError):
    """The bytes are not a well-formed protobuf message."""


def _varint(data: bytes, pos: int) -> tuple[int, int]:
    result = 0
    shift = 0
    while True:
        if pos >= len(data):
            raise WireError("truncated varint")
        byte = data[pos]
        pos += 1
        result |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return result, pos
        shift += 7
        if shift > 63:
            raise WireError("varint too long")


def decode_fields(data: bytes) -> Fields:
    """Split one message into its fields.  Varints come back as ``int``, fixed64/fixed32 and
    length-delimited values as ``bytes`` (decode them with :func:`as_double` or recursively)."""
    fields: Fields = {}
    pos = 0
    end = len(data)
    while pos < end:
        key, pos = _varint(data, pos)
        number, wire_type = key >> 3, key & 7
        value: int | bytes
        if wire_type == 0:
            value, pos = _varint(data, pos)
        elif wire_type == 1:
            value, pos = data[pos : pos + 8], pos + 8
        elif wire_type == 2:
            length, pos = _varint(data, pos)
            value, pos = data[pos : pos + length], pos + length
        elif wire_type == 5:
            value, pos = data[pos : pos + 4], pos + 4
        else:
            raise WireError(f"unsupported wire type {wire_type}")
        if pos > end:
            raise WireError("truncated field")
        fields.setdefault(number, []).append(value)
    return fields


def _last(fields: Fields, number: int) -> int | bytes | None:
    values = fields.get(number)
    return values[-1] if values else None


def as_double(fields: Fields, number: int) -> float:
    """A ``double`` field (0.0 when absent, as proto3 omits defaults)."""
    raw = _last(fields, number)
    if isinstance(raw, bytes) and len(raw) == 8:
        return float(struct.unpack("<d", raw)[0])
    return 0.0


def as_bytes(fields: Fields, number: int) -> bytes:
    raw = _last(fields, number)
    return raw if isinstance(raw, bytes) else b""


def as_str(fields: Fields, number: int) -> str:
    return as_bytes(fields, number).decode("utf-8", errors="replace")


def as_int(fields: Fields, number: int) -> int:
    raw = _last(fields, number)
    return raw if isinstance(raw, int) else 0


def timestamp_s(fields: Fields, number: int) -> float:
    """A ``google.protobuf.Timestamp`` sub-message (seconds=1, nanos=2) as float seconds."""
    sub = decode_fields(as_bytes(fields, number))
    return as_int(sub, 1) + as_int(sub, 2) * 1e-9


@dataclass(frozen=True, slots=True)
class PoseRecord:
    """A decoded ``foxglove.PoseInFrame``: position (m) and yaw (rad) about z."""

    stamp_s: float
    frame_id: str
    x_m: float
    y_m: float
    z_m: float
    yaw_rad: float


def decode_pose_in_frame(data: bytes) -> PoseRecord:
    """``foxglove.PoseInFrame``: timestamp=1, frame_id=2, pose=3 {position=1, orientation=2}."""
    import math

    top = decode_fields(data)
    pose = decode_fields(as_bytes(top, 3))
    pos = decode_fields(as_bytes(pose, 1))
    quat = decode_fields(as_bytes(pose, 2))
    qx, qy, qz, qw = (as_double(quat, i) for i in (1, 2, 3, 4))
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return PoseRecord(
        timestamp_s(top, 1),
        as_str(top, 2),
        as_double(pos, 1),
        as_double(pos, 2),
        as_double(pos, 3),
        yaw,
    )


@dataclass(frozen=True, slots=True)
class ImageRecord:
    """A decoded ``foxglove.CompressedImage``."""

    stamp_s: float
    frame_id: str
    data: bytes
    format: str


def decode_compressed_image(data: bytes) -> ImageRecord:
    """``foxglove.CompressedImage``: timestamp=1, data=2, format=3, frame_id=4."""
    top = decode_fields(data)
    return ImageRecord(timestamp_s(top, 1), as_str(top, 4), as_bytes(top, 2), as_str(top, 3))
