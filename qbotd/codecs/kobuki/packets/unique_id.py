"""Unique device id (sub-payload 19)."""

from __future__ import annotations

import struct
from dataclasses import dataclass

from qbotd.codecs.kobuki.framing import sub_payload
from qbotd.codecs.kobuki.ids import FeedbackId


@dataclass(frozen=True, slots=True)
class UniqueId:
    udid0: int
    udid1: int
    udid2: int

    def __str__(self) -> str:
        return f"{self.udid0}-{self.udid1}-{self.udid2}"


def decode(data: bytes) -> UniqueId | None:
    """The packet, or ``None`` when ``data`` has the wrong length."""
    if len(data) != 12:
        return None
    return UniqueId(*struct.unpack("<III", data))


def encode(data: UniqueId) -> bytes:
    return sub_payload(FeedbackId.UNIQUE_ID, struct.pack("<III", data.udid0, data.udid1, data.udid2))
