"""Docking IR (sub-payload 3): the dock's beacons as the three receivers see them."""

from __future__ import annotations

from dataclasses import dataclass

from qbotd.codecs.kobuki.framing import sub_payload
from qbotd.codecs.kobuki.ids import FeedbackId


@dataclass(frozen=True, slots=True)
class DockingIr:
    right: int
    central: int
    left: int


def decode(data: bytes) -> DockingIr | None:
    """The packet, or ``None`` when ``data`` has the wrong length."""
    if len(data) != 3:
        return None
    return DockingIr(data[0], data[1], data[2])


def encode(data: DockingIr) -> bytes:
    return sub_payload(FeedbackId.DOCKING_IR, bytes((data.right, data.central, data.left)))
