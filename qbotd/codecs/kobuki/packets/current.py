"""Motor current (sub-payload 6), 10 mA units."""

from __future__ import annotations

from dataclasses import dataclass

from qbotd.codecs.kobuki.framing import sub_payload
from qbotd.codecs.kobuki.ids import FeedbackId


@dataclass(frozen=True, slots=True)
class Current:
    """Sub-payload 6: motor currents in 10 mA units."""

    left: int
    right: int

    @property
    def left_a(self) -> float:
        return self.left * 0.01

    @property
    def right_a(self) -> float:
        return self.right * 0.01


def decode(data: bytes) -> Current | None:
    """The packet, or ``None`` when ``data`` has the wrong length."""
    if len(data) != 2:
        return None
    return Current(data[0], data[1])


def encode(data: Current) -> bytes:
    return sub_payload(FeedbackId.CURRENT, bytes((data.left, data.right)))
