"""Kobuki commands (host → base): encoders for every command sub-payload, their decoded forms (what
the simulated base receives), and :func:`decode_commands`."""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass

from qbotd.codecs.kobuki.framing import frame, iter_sub_payloads, sub_payload
from qbotd.codecs.kobuki.ids import CommandId
from qbotd.codecs.kobuki.units import velocity_to_speed_radius


class SoundSequence(enum.IntEnum):
    ON = 0
    OFF = 1
    RECHARGE = 2
    BUTTON = 3
    ERROR = 4
    CLEANING_START = 5
    CLEANING_END = 6


class RequestExtra(enum.IntFlag):
    HARDWARE_VERSION = 0x01
    FIRMWARE_VERSION = 0x02
    UNIQUE_ID = 0x08


class GpOutput(enum.IntFlag):
    DIGITAL_0 = 0x0001
    DIGITAL_1 = 0x0002
    DIGITAL_2 = 0x0004
    DIGITAL_3 = 0x0008
    POWER_3V3 = 0x0010
    POWER_5V = 0x0020
    POWER_12V_5A = 0x0040
    POWER_12V_1A5 = 0x0080
    LED1_RED = 0x0100
    LED1_GREEN = 0x0200
    LED2_RED = 0x0400
    LED2_GREEN = 0x0800


POWER_RAILS = GpOutput.POWER_3V3 | GpOutput.POWER_5V | GpOutput.POWER_12V_5A | GpOutput.POWER_12V_1A5
"""The external power rails, on as the firmware boots (kobuki_core keeps them on when it sets the
LEDs): every General Purpose Output we send carries them, or the Kinect's 12 V would go dark."""
_LED_BITS = {
    "off": (0, 0),
    "red": (GpOutput.LED1_RED, GpOutput.LED2_RED),
    "green": (GpOutput.LED1_GREEN, GpOutput.LED2_GREEN),
    "orange": (GpOutput.LED1_RED | GpOutput.LED1_GREEN, GpOutput.LED2_RED | GpOutput.LED2_GREEN),
}



def led_output(led1: str, led2: str, keep: int = POWER_RAILS) -> bytes:
    """Sub-payload 12 showing ``led1``/``led2`` (off, red, green, orange), the other bits from ``keep``."""
    try:
        bits = _LED_BITS[led1][0] | _LED_BITS[led2][1]
    except KeyError as exc:
        raise ValueError(f"LED colour must be one of {', '.join(_LED_BITS)}, got {exc.args[0]!r}") from None
    return gp_output((keep & 0x00FF) | bits)


def sound_sequence_named(name: str) -> bytes:
    """Sub-payload 4 for a sequence named as in robot.toml (``on``, ``error``, ``cleaning_start``…)."""
    try:
        return sound_sequence(SoundSequence[name.upper()])
    except KeyError:
        known = ", ".join(s.name.lower() for s in SoundSequence)
        raise ValueError(f"sound must be one of {known}, got {name!r}") from None


def base_control(speed_mm_s: int, radius_mm: int) -> bytes:
    """Sub-payload 1: follow an arc of ``radius_mm`` at ``speed_mm_s`` (both int16)."""
    return sub_payload(CommandId.BASE_CONTROL, struct.pack("<hh", speed_mm_s, radius_mm))


def sound(frequency_hz: float, duration_ms: int) -> bytes:
    """Sub-payload 3: a tone; note = 1/(f·2.75 µs)."""
    if frequency_hz <= 0 or not 0 <= duration_ms <= 255:
        raise ValueError(f"bad tone {frequency_hz} Hz / {duration_ms} ms")
    note = max(0, min(0xFFFF, int(1.0 / (frequency_hz * 0.00000275))))
    return sub_payload(CommandId.SOUND, struct.pack("<HB", note, duration_ms))


def sound_sequence(sequence: SoundSequence) -> bytes:
    """Sub-payload 4: one of the firmware's built-in sound sequences."""
    return sub_payload(CommandId.SOUND_SEQUENCE, struct.pack("<B", int(sequence)))


def request_extra(flags: RequestExtra) -> bytes:
    """Sub-payload 9: ask for hardware/firmware version and unique id (answered once each)."""
    return sub_payload(CommandId.REQUEST_EXTRA, struct.pack("<H", int(flags)))


def gp_output(flags: GpOutput | int) -> bytes:
    """Sub-payload 12: digital outputs, power rails and the two LEDs."""
    return sub_payload(CommandId.GENERAL_PURPOSE_OUTPUT, struct.pack("<H", int(flags) & 0xFFFF))


def set_controller_gain(user: bool, p: float, i: float, d: float) -> bytes:
    """Sub-payload 13: wheel PID gains (sent ×1000); ``user=False`` restores the factory gains."""
    scaled = [int(round(g * 1000.0)) for g in (p, i, d)]
    if any(not 0 <= g <= 0xFFFFFFFF for g in scaled):
        raise ValueError(f"controller gains out of range: {p}, {i}, {d}")
    return sub_payload(CommandId.SET_CONTROLLER_GAIN, struct.pack("<BIII", int(user), *scaled))


def get_controller_gain() -> bytes:
    """Sub-payload 14: ask for the controller gains (answered with Controller Info, 21)."""
    return sub_payload(CommandId.GET_CONTROLLER_GAIN, b"\x00")


def command_packet(*sub_payloads: bytes) -> bytes:
    """A complete command packet carrying the given sub-payloads."""
    return frame(b"".join(sub_payloads))


def velocity_packet(linear_mps: float, angular_radps: float, wheel_base_m: float) -> bytes:
    """A complete Base Control packet for body velocity (v, ω)."""
    return command_packet(base_control(*velocity_to_speed_radius(linear_mps, angular_radps, wheel_base_m)))


@dataclass(frozen=True, slots=True)
class BaseControl:
    speed_mm_s: int
    radius_mm: int


@dataclass(frozen=True, slots=True)
class Sound:
    note: int
    duration_ms: int

    @property
    def frequency_hz(self) -> float:
        return 1.0 / (self.note * 0.00000275) if self.note else 0.0


@dataclass(frozen=True, slots=True)
class SoundSequenceCommand:
    sequence: int


@dataclass(frozen=True, slots=True)
class RequestExtraCommand:
    flags: int


@dataclass(frozen=True, slots=True)
class GpOutputCommand:
    flags: int


@dataclass(frozen=True, slots=True)
class SetControllerGain:
    gain_type: int
    p: int
    i: int
    d: int


@dataclass(frozen=True, slots=True)
class GetControllerGain:
    pass


Command = (
    BaseControl
    | Sound
    | SoundSequenceCommand
    | RequestExtraCommand
    | GpOutputCommand
    | SetControllerGain
    | GetControllerGain
)


def decode_commands(payload: bytes) -> tuple[list[Command], list[int]]:
    """Decode a command payload → (commands, ids of skipped unknown/malformed sub-payloads)."""
    commands: list[Command] = []
    skipped: list[int] = []
    for sub_id, data in iter_sub_payloads(payload):
        n = len(data)
        if sub_id == CommandId.BASE_CONTROL and n == 4:
            commands.append(BaseControl(*struct.unpack("<hh", data)))
        elif sub_id == CommandId.SOUND and n == 3:
            commands.append(Sound(*struct.unpack("<HB", data)))
        elif sub_id == CommandId.SOUND_SEQUENCE and n == 1:
            commands.append(SoundSequenceCommand(data[0]))
        elif sub_id == CommandId.REQUEST_EXTRA and n == 2:
            commands.append(RequestExtraCommand(struct.unpack("<H", data)[0]))
        elif sub_id == CommandId.GENERAL_PURPOSE_OUTPUT and n == 2:
            commands.append(GpOutputCommand(struct.unpack("<H", data)[0]))
        elif sub_id == CommandId.SET_CONTROLLER_GAIN and n == 13:
            commands.append(SetControllerGain(*struct.unpack("<BIII", data)))
        elif sub_id == CommandId.GET_CONTROLLER_GAIN and n == 1:
            commands.append(GetControllerGain())
        else:
            skipped.append(sub_id)
    return commands, skipped
