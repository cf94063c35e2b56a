"""Inertial sensor (sub-payload 4): the base's own integrated heading and yaw rate."""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from qbotd.codecs.kobuki.framing import sub_payload
from qbotd.codecs.kobuki.ids import FeedbackId


@dataclass(frozen=True, slots=True)
class Inertial:
    """Sub-payload 4: the base's own integrated heading and yaw rate."""

    angle_cdeg: int
    """Heading in 0.01°."""
    rate_cdeg_s: int
    """Yaw rate in 0.01°/s."""

    @property
    def angle_rad(self) -> float:
        return math.radians(self.angle_cdeg / 100.0)

    @property
    def rate_radps(self) -> float:
        return math.radians(self.rate_cdeg_s / 100.0)


def decode(data: bytes) -> Inertial | None:
    """The packet, or ``None`` when ``data`` has the wrong length."""
    if len(data) != 7:
        return None
    angle, rate = struct.unpack_from("<hh", data)
    return Inertial(angle, rate)


def encode(data: Inertial) -> bytes:
    return sub_payload(FeedbackId.INERTIAL, struct.pack("<hh3x", data.angle_cdeg, data.rate_cdeg_s))
