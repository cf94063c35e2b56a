"""Cliff sensors (sub-payload 5): the three raw ADC readings."""

from __future__ import annotations

import struct
from dataclasses import dataclass

from qbotd.codecs.kobuki.framing import sub_payload
from qbotd.codecs.kobuki.ids import FeedbackId


@dataclass(frozen=True, slots=True)
class CliffAdc:
    right: int
    centre: int
    left: int


def decode(data: bytes) -> CliffAdc | None:
    """The packet, or ``None`` when ``data`` has the wrong length."""
    if len(data) != 6:
        return None
    return CliffAdc(*struct.unpack("<HHH", data))


def encode(data: CliffAdc) -> bytes:
    return sub_payload(FeedbackId.CLIFF, struct.pack("<HHH", data.right, data.centre, data.left))
