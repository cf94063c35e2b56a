"""Raw 3-axis gyro (sub-payload 13): N samples, 0.00875 °/s per digit."""

from __future__ import annotations

import struct
from dataclasses import dataclass

from qbotd.codecs.kobuki.framing import sub_payload
from qbotd.codecs.kobuki.ids import FeedbackId


@dataclass(frozen=True, slots=True)
class RawGyro:
    """Sub-payload 13: N raw (x, y, z) gyro samples, 0.00875 °/s per digit."""

    frame_id: int
    samples: tuple[tuple[int, int, int], ...]


def decode(data: bytes) -> RawGyro | None:
    """The packet, or ``None`` when ``data`` has the wrong length."""
    if len(data) < 2 or (len(data) - 2) % 6 or data[1] != (len(data) - 2) // 2:
        return None
    values = struct.unpack_from(f"<{(len(data) - 2) // 2}h", data, 2)
    samples = tuple((values[k], values[k + 1], values[k + 2]) for k in range(0, len(values), 3))
    return RawGyro(data[0], samples)


def encode(data: RawGyro) -> bytes:
    flat = [v for sample in data.samples for v in sample]
    return sub_payload(
        FeedbackId.RAW_GYRO, struct.pack(f"<BB{len(flat)}h", data.frame_id, len(flat), *flat)
    )
