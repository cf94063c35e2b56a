"""Basic sensor data (sub-payload 1, 15 bytes, streamed at 50 Hz): bumpers, wheel drops, cliffs, encoders, PWM, buttons, charger, battery, overcurrent."""

from __future__ import annotations

import struct
from dataclasses import dataclass

from qbotd.codecs.kobuki.framing import sub_payload
from qbotd.codecs.kobuki.ids import FeedbackId


@dataclass(frozen=True, slots=True)
class BasicSensorData:
    """Sub-payload 1 (15 bytes), streamed at 50 Hz."""

    timestamp_ms: int
    bumper: int
    """0x01 right, 0x02 centre, 0x04 left."""
    wheel_drop: int
    """0x01 right, 0x02 left."""
    cliff: int
    """0x01 right, 0x02 centre, 0x04 left."""
    left_encoder: int
    right_encoder: int
    left_pwm: int
    right_pwm: int
    buttons: int
    charger: int
    battery_dv: int
    """Battery voltage in 0.1 V."""
    overcurrent: int

    FORMAT = "<HBBBHHbbBBBB"

    @property
    def battery_v(self) -> float:
        return self.battery_dv / 10.0


def decode(data: bytes) -> BasicSensorData | None:
    """The packet, or ``None`` when ``data`` has the wrong length."""
    if len(data) != 15:
        return None
    return BasicSensorData(*struct.unpack(BasicSensorData.FORMAT, data))


def encode(data: BasicSensorData) -> bytes:
    return sub_payload(
        FeedbackId.BASIC_SENSOR_DATA,
        struct.pack(
            BasicSensorData.FORMAT,
            data.timestamp_ms & 0xFFFF,
            data.bumper,
            data.wheel_drop,
            data.cliff,
            data.left_encoder & 0xFFFF,
            data.right_encoder & 0xFFFF,
            data.left_pwm,
            data.right_pwm,
            data.buttons,
            data.charger,
            data.battery_dv,
            data.overcurrent,
        ),
    )
