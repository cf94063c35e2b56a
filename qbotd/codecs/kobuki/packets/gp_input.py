"""General-purpose input (sub-payload 16): digital inputs and four 12-bit ADCs."""

from __future__ import annotations

import struct
from dataclasses import dataclass

from qbotd.codecs.kobuki.framing import sub_payload
from qbotd.codecs.kobuki.ids import FeedbackId


@dataclass(frozen=True, slots=True)
class GpInput:
    digital: int
    analog: tuple[int, int, int, int]
    """12-bit ADC readings."""


def decode(data: bytes) -> GpInput | None:
    """The packet, or ``None`` when ``data`` has the wrong length."""
    if len(data) != 16:
        return None
    digital, a0, a1, a2, a3 = struct.unpack_from("<HHHHH", data)
    return GpInput(digital, (a0, a1, a2, a3))


def encode(data: GpInput) -> bytes:
    return sub_payload(FeedbackId.GP_INPUT, struct.pack("<HHHHH6x", data.digital, *data.analog))
