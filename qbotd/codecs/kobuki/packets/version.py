"""Hardware and firmware version (sub-payloads 10 and 11)."""

from __future__ import annotations

from dataclasses import dataclass

from qbotd.codecs.kobuki.framing import sub_payload
from qbotd.codecs.kobuki.ids import FeedbackId


@dataclass(frozen=True, slots=True)
class Version:
    """Sub-payloads 10 (hardware) and 11 (firmware)."""

    kind: str
    major: int
    minor: int
    patch: int

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}.{self.patch}"


def decode(data: bytes, kind: str) -> Version | None:
    """The ``kind`` ("hardware" or "firmware") version, or ``None`` when ``data`` has the wrong length."""
    if len(data) != 4:
        return None
    return Version(kind, data[2], data[1], data[0])


def encode(data: Version) -> bytes:
    sub_id = FeedbackId.HARDWARE_VERSION if data.kind == "hardware" else FeedbackId.FIRMWARE_VERSION
    return sub_payload(sub_id, bytes((data.patch, data.minor, data.major, 0)))
