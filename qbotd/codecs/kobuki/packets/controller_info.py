"""Controller info (sub-payload 21): the wheel PID gains in use."""

from __future__ import annotations

import struct
from dataclasses import dataclass

from qbotd.codecs.kobuki.framing import sub_payload
from qbotd.codecs.kobuki.ids import FeedbackId


@dataclass(frozen=True, slots=True)
class ControllerInfo:
    gain_type: int
    p: int
    i: int
    d: int


def decode(data: bytes) -> ControllerInfo | None:
    """The packet, or ``None`` when ``data`` has the wrong length."""
    if len(data) != 13:
        return None
    return ControllerInfo(*struct.unpack("<BIII", data))


def encode(data: ControllerInfo) -> bytes:
    return sub_payload(
        FeedbackId.CONTROLLER_INFO, struct.pack("<BIII", data.gain_type, data.p, data.i, data.d)
    )
