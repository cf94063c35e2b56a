"""The Kobuki serial protocol: packet framing, command encoders, typed feedback decoders.

Both directions use one frame: ``AA 55 | LEN | PAYLOAD | CS`` where LEN counts payload bytes and
CS is the XOR of LEN and every payload byte.  A payload is a run of sub-payloads
``ID | LEN | DATA`` with little-endian fields.  The stream is never split on ``AA 55`` (that pair
occurs inside data): :class:`PacketParser` is a state machine that locates a header, reads the
length, waits for the body and checksum, and on any failure drops exactly one byte and searches
again, so a real packet hidden behind a false header is still found.

Everything here is pure (no I/O, no clocks): the transport feeds bytes in, the base and the
simulated Kobuki consume the decoded dataclasses.
"""

from __future__ import annotations

import enum
import math
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from functools import reduce
from operator import xor

HEADER = b"\xaa\x55"
MAX_PAYLOAD = 255

TICKS_PER_M = 11724.42
"""Encoder ticks per metre of wheel travel (52 ticks/rev × 6545/132 gear ÷ (2π·0.035 m))."""
M_PER_TICK = 1.0 / TICKS_PER_M
FIRMWARE_WHEEL_BASE_M = 0.23
"""The wheel base the Kobuki firmware uses to turn (speed, radius) into wheel speeds."""
GYRO_DEG_PER_DIGIT = 0.00875


def battery_percent(voltage_v: float) -> float:
    """Kobuki's charge estimate of its 4S Li-ion pack: 95·(V − 13.2)/(16.5 − 13.2) + 5, clipped to
    [0, 100] %.  The real base's driver and the fake world both report it."""
    return max(0.0, min(100.0, 95.0 * (voltage_v - 13.2) / (16.5 - 13.2) + 5.0))


def checksum(body: bytes | bytearray | memoryview) -> int:
    """XOR of every byte of ``LEN | PAYLOAD``."""
    return reduce(xor, body, 0)


def frame(payload: bytes) -> bytes:
    """Wrap a payload (one or more sub-payloads) into a complete packet."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload too long: {len(payload)} bytes > {MAX_PAYLOAD}")
    body = bytes((len(payload),)) + payload
    return HEADER + body + bytes((checksum(body),))


def sub_payload(sub_id: int, data: bytes) -> bytes:
    """One ``ID | LEN | DATA`` sub-payload."""
    if not 0 <= sub_id <= 255 or len(data) > 253:
        raise ValueError(f"bad sub-payload id {sub_id} or length {len(data)}")
    return bytes((sub_id, len(data))) + data


# --------------------------------------------------------------------------- commands (host → base)


class CommandId(enum.IntEnum):
    BASE_CONTROL = 1
    SOUND = 3
    SOUND_SEQUENCE = 4
    REQUEST_EXTRA = 9
    GENERAL_PURPOSE_OUTPUT = 12
    SET_CONTROLLER_GAIN = 13
    GET_CONTROLLER_GAIN = 14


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


_INT16_MIN, _INT16_MAX = -32768, 32767
_EPSILON = 1e-4


def _int16(value: float) -> int:
    """Truncate toward zero and clamp to int16."""
    return max(_INT16_MIN, min(_INT16_MAX, int(value)))


def velocity_to_speed_radius(
    linear_mps: float, angular_radps: float, wheel_base_m: float
) -> tuple[int, int]:
    """(v, ω) → Base Control (speed mm/s, radius mm), exactly as the reference driver does it.

    A radius beyond int16 is a straight line to within 1/32.767 m⁻¹ of curvature: it is sent as
    radius 0 (the reference driver's int16 cast would wrap it into a tight turn instead).  A radius
    under 2 mm is sent as a turn in place: truncated it would be ±1, the turn-in-place code, and
    −1 with the arc's speed (R − b/2)·ω spins the wrong way (the reference driver sends it).
    Non-finite input is a stop.
    """
    v, w = linear_mps, angular_radps
    if not (math.isfinite(v) and math.isfinite(w)):
        return 0, 0
    if abs(w) < _EPSILON:
        return _int16(1000.0 * v), 0
    radius_mm = 1000.0 * v / w
    if abs(v) < _EPSILON or abs(radius_mm) < 2.0:
        return _int16(1000.0 * wheel_base_m * w / 2.0), 1
    if abs(radius_mm) > _INT16_MAX:
        return _int16(1000.0 * v), 0
    half_mm = 1000.0 * wheel_base_m / 2.0
    speed = (radius_mm + half_mm) * w if radius_mm > 0 else (radius_mm - half_mm) * w
    return _int16(speed), _int16(radius_mm)


def speed_radius_to_wheels(
    speed_mm_s: int, radius_mm: int, wheel_base_m: float = FIRMWARE_WHEEL_BASE_M
) -> tuple[float, float]:
    """Base Control → (left, right) wheel rim speeds in m/s, the way the firmware executes it.

    radius 0 drives straight; |radius| = 1 turns in place with ``speed`` on the right wheel
    (counter-clockwise for speed > 0); otherwise ``speed`` is the outer wheel of an arc of
    ``radius`` mm (R > 0 counter-clockwise).
    """
    speed = speed_mm_s / 1000.0
    if radius_mm == 0:
        return speed, speed
    if abs(radius_mm) == 1:
        return -speed, speed
    radius = radius_mm / 1000.0
    half = wheel_base_m / 2.0
    omega = speed / (radius + half) if radius > 0 else speed / (radius - half)
    return omega * (radius - half), omega * (radius + half)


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


# --------------------------------------------------------------------------- feedback (base → host)


class FeedbackId(enum.IntEnum):
    BASIC_SENSOR_DATA = 1
    DOCKING_IR = 3
    INERTIAL = 4
    CLIFF = 5
    CURRENT = 6
    HARDWARE_VERSION = 10
    FIRMWARE_VERSION = 11
    RAW_GYRO = 13
    GP_INPUT = 16
    UNIQUE_ID = 19
    CONTROLLER_INFO = 21


class Charger(enum.IntEnum):
    DISCHARGING = 0
    DOCK_CHARGED = 2
    DOCK_CHARGING = 6
    ADAPTER_CHARGED = 18
    ADAPTER_CHARGING = 22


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


@dataclass(frozen=True, slots=True)
class DockingIr:
    right: int
    central: int
    left: int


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


@dataclass(frozen=True, slots=True)
class CliffAdc:
    right: int
    centre: int
    left: int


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


@dataclass(frozen=True, slots=True)
class Version:
    """Sub-payloads 10 (hardware) and 11 (firmware)."""

    kind: str
    major: int
    minor: int
    patch: int

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}.{self.patch}"


@dataclass(frozen=True, slots=True)
class RawGyro:
    """Sub-payload 13: N raw (x, y, z) gyro samples, 0.00875 °/s per digit."""

    frame_id: int
    samples: tuple[tuple[int, int, int], ...]


@dataclass(frozen=True, slots=True)
class GpInput:
    digital: int
    analog: tuple[int, int, int, int]
    """12-bit ADC readings."""


@dataclass(frozen=True, slots=True)
class UniqueId:
    udid0: int
    udid1: int
    udid2: int

    def __str__(self) -> str:
        return f"{self.udid0}-{self.udid1}-{self.udid2}"


@dataclass(frozen=True, slots=True)
class ControllerInfo:
    gain_type: int
    p: int
    i: int
    d: int


@dataclass(slots=True)
class Feedback:
    """One decoded feedback packet: the sub-payloads it carried (None where absent)."""

    basic: BasicSensorData | None = None
    docking_ir: DockingIr | None = None
    inertial: Inertial | None = None
    cliff: CliffAdc | None = None
    current: Current | None = None
    hardware_version: Version | None = None
    firmware_version: Version | None = None
    raw_gyro: RawGyro | None = None
    gp_input: GpInput | None = None
    unique_id: UniqueId | None = None
    controller_info: ControllerInfo | None = None
    unknown: list[int] = field(default_factory=list)
    """IDs of sub-payloads skipped because they are not in the protocol table."""
    malformed: list[int] = field(default_factory=list)
    """IDs of known sub-payloads with the wrong length (skipped, never raised)."""


def _decode_basic(data: bytes, out: Feedback) -> bool:
    if len(data) != 15:
        return False
    out.basic = BasicSensorData(*struct.unpack(BasicSensorData.FORMAT, data))
    return True


def _decode_docking(data: bytes, out: Feedback) -> bool:
    if len(data) != 3:
        return False
    out.docking_ir = DockingIr(data[0], data[1], data[2])
    return True


def _decode_inertial(data: bytes, out: Feedback) -> bool:
    if len(data) != 7:
        return False
    angle, rate = struct.unpack_from("<hh", data)
    out.inertial = Inertial(angle, rate)
    return True


def _decode_cliff(data: bytes, out: Feedback) -> bool:
    if len(data) != 6:
        return False
    out.cliff = CliffAdc(*struct.unpack("<HHH", data))
    return True


def _decode_current(data: bytes, out: Feedback) -> bool:
    if len(data) != 2:
        return False
    out.current = Current(data[0], data[1])
    return True


def _decode_version(kind: str) -> Callable[[bytes, Feedback], bool]:
    def decode(data: bytes, out: Feedback) -> bool:
        if len(data) != 4:
            return False
        version = Version(kind, data[2], data[1], data[0])
        if kind == "hardware":
            out.hardware_version = version
        else:
            out.firmware_version = version
        return True

    return decode


def _decode_raw_gyro(data: bytes, out: Feedback) -> bool:
    if len(data) < 2 or (len(data) - 2) % 6 or data[1] != (len(data) - 2) // 2:
        return False
    values = struct.unpack_from(f"<{(len(data) - 2) // 2}h", data, 2)
    samples = tuple((values[k], values[k + 1], values[k + 2]) for k in range(0, len(values), 3))
    out.raw_gyro = RawGyro(data[0], samples)
    return True


def _decode_gp_input(data: bytes, out: Feedback) -> bool:
    if len(data) != 16:
        return False
    digital, a0, a1, a2, a3 = struct.unpack_from("<HHHHH", data)
    out.gp_input = GpInput(digital, (a0, a1, a2, a3))
    return True


def _decode_unique_id(data: bytes, out: Feedback) -> bool:
    if len(data) != 12:
        return False
    out.unique_id = UniqueId(*struct.unpack("<III", data))
    return True


def _decode_controller_info(data: bytes, out: Feedback) -> bool:
    if len(data) != 13:
        return False
    out.controller_info = ControllerInfo(*struct.unpack("<BIII", data))
    return True


_FEEDBACK_DECODERS: dict[int, Callable[[bytes, Feedback], bool]] = {
    FeedbackId.BASIC_SENSOR_DATA: _decode_basic,
    FeedbackId.DOCKING_IR: _decode_docking,
    FeedbackId.INERTIAL: _decode_inertial,
    FeedbackId.CLIFF: _decode_cliff,
    FeedbackId.CURRENT: _decode_current,
    FeedbackId.HARDWARE_VERSION: _decode_version("hardware"),
    FeedbackId.FIRMWARE_VERSION: _decode_version("firmware"),
    FeedbackId.RAW_GYRO: _decode_raw_gyro,
    FeedbackId.GP_INPUT: _decode_gp_input,
    FeedbackId.UNIQUE_ID: _decode_unique_id,
    FeedbackId.CONTROLLER_INFO: _decode_controller_info,
}


def iter_sub_payloads(payload: bytes) -> Iterable[tuple[int, bytes]]:
    """Yield ``(id, data)`` for each sub-payload; stops at a truncated trailing one."""
    pos, end = 0, len(payload)
    while pos + 2 <= end:
        sub_id, length = payload[pos], payload[pos + 1]
        start = pos + 2
        if start + length > end:
            return
        yield sub_id, payload[start : start + length]
        pos = start + length


def sub_payloads_tile(payload: bytes | bytearray) -> bool:
    """True when the sub-payload headers cover the payload exactly (a structural sanity check)."""
    pos, end = 0, len(payload)
    while pos + 2 <= end:
        pos += 2 + payload[pos + 1]
    return pos == end


def decode_feedback(payload: bytes) -> Feedback:
    """Decode every sub-payload of a feedback packet; never raises on bad content."""
    out = Feedback()
    for sub_id, data in iter_sub_payloads(payload):
        decoder = _FEEDBACK_DECODERS.get(sub_id)
        if decoder is None:
            out.unknown.append(sub_id)
        elif not decoder(data, out):
            out.malformed.append(sub_id)
    if not sub_payloads_tile(payload):
        out.malformed.append(-1)
    return out


# Feedback encoders: what the (simulated) base sends.  Each mirrors its decoder above.


def encode_basic(data: BasicSensorData) -> bytes:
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


def encode_docking_ir(data: DockingIr) -> bytes:
    return sub_payload(FeedbackId.DOCKING_IR, bytes((data.right, data.central, data.left)))


def encode_inertial(data: Inertial) -> bytes:
    return sub_payload(FeedbackId.INERTIAL, struct.pack("<hh3x", data.angle_cdeg, data.rate_cdeg_s))


def encode_cliff(data: CliffAdc) -> bytes:
    return sub_payload(FeedbackId.CLIFF, struct.pack("<HHH", data.right, data.centre, data.left))


def encode_current(data: Current) -> bytes:
    return sub_payload(FeedbackId.CURRENT, bytes((data.left, data.right)))


def encode_version(data: Version) -> bytes:
    sub_id = FeedbackId.HARDWARE_VERSION if data.kind == "hardware" else FeedbackId.FIRMWARE_VERSION
    return sub_payload(sub_id, bytes((data.patch, data.minor, data.major, 0)))


def encode_raw_gyro(data: RawGyro) -> bytes:
    flat = [v for sample in data.samples for v in sample]
    return sub_payload(
        FeedbackId.RAW_GYRO, struct.pack(f"<BB{len(flat)}h", data.frame_id, len(flat), *flat)
    )


def encode_gp_input(data: GpInput) -> bytes:
    return sub_payload(FeedbackId.GP_INPUT, struct.pack("<HHHHH6x", data.digital, *data.analog))


def encode_unique_id(data: UniqueId) -> bytes:
    return sub_payload(FeedbackId.UNIQUE_ID, struct.pack("<III", data.udid0, data.udid1, data.udid2))


def encode_controller_info(data: ControllerInfo) -> bytes:
    return sub_payload(
        FeedbackId.CONTROLLER_INFO, struct.pack("<BIII", data.gain_type, data.p, data.i, data.d)
    )


# Command decoders: what the (simulated) base receives.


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


# --------------------------------------------------------------------------- framing state machine


class _State(enum.Enum):
    HEADER = "header"
    LENGTH = "length"
    BODY = "body"


@dataclass(slots=True)
class ParserStats:
    """Counters for status and the link-quality log."""

    packets: int = 0
    bytes_in: int = 0
    checksum_errors: int = 0
    structure_errors: int = 0
    bytes_dropped: int = 0


class PacketParser:
    """Streaming frame finder: bytes in (any chunking), complete payloads out.

    States: HEADER (look for ``AA 55``) → LENGTH (one byte) → BODY (wait for LEN payload bytes
    plus the checksum).  A frame whose checksum fails — or, when ``validate`` is given, whose
    payload fails it — is not a frame: exactly one byte (its ``AA``) is dropped and the search
    restarts right after it, so a genuine packet that starts inside the false frame is found.
    Memory is bounded: at most one maximal frame (259 bytes) is held while waiting.  The price of
    never guessing: a false header delays the packets behind it until its LEN + 1 bytes have
    arrived (at most 256 bytes, about three feedback periods at 50 Hz).
    """

    def __init__(self, validate: Callable[[bytes], bool] | None = sub_payloads_tile) -> None:
        self._buf = bytearray()
        self._pos = 0
        self._state = _State.HEADER
        self._validate = validate
        self.stats = ParserStats()

    @property
    def pending(self) -> int:
        """Bytes held while waiting for the rest of a frame."""
        return len(self._buf) - self._pos

    def reset(self) -> None:
        """Forget any partial frame (after a reconnect)."""
        self.stats.bytes_dropped += self.pending
        self._buf.clear()
        self._pos = 0
        self._state = _State.HEADER

    def _drop_one(self) -> None:
        self._pos += 1
        self.stats.bytes_dropped += 1
        self._state = _State.HEADER

    def feed(self, data: bytes | bytearray | memoryview) -> list[bytes]:
        """Consume ``data``; return the payloads of every frame it completed, in order."""
        self.stats.bytes_in += len(data)
        buf = self._buf
        buf += data
        out: list[bytes] = []
        pos = self._pos
        while True:
            if self._state is _State.HEADER:
                found = buf.find(HEADER, pos)
                if found < 0:
                    # Keep a trailing AA: it may be the first half of a header.
                    keep = 1 if buf and buf[-1] == 0xAA else 0
                    self.stats.bytes_dropped += len(buf) - keep - pos
                    pos = len(buf) - keep
                    break
                self.stats.bytes_dropped += found - pos
                pos = found
                self._state = _State.LENGTH
            if self._state is _State.LENGTH:
                if len(buf) - pos < 3:
                    break
                self._state = _State.BODY
            length = buf[pos + 2]
            end = pos + 3 + length + 1
            if len(buf) < end:
                break
            body = buf[pos + 2 : end]
            if checksum(body) != 0:
                self.stats.checksum_errors += 1
                self._pos = pos
                self._drop_one()
                pos = self._pos
                continue
            payload = bytes(body[1:-1])
            if self._validate is not None and not self._validate(payload):
                self.stats.structure_errors += 1
                self._pos = pos
                self._drop_one()
                pos = self._pos
                continue
            out.append(payload)
            self.stats.packets += 1
            pos = end
            self._state = _State.HEADER
        if pos > 4096 or pos == len(buf):
            del buf[:pos]
            pos = 0
        self._pos = pos
        return out
