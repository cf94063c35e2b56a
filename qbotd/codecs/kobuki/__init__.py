"""The Kobuki serial protocol: packet framing, command encoders, typed feedback decoders — the
codec the QBot2 driver and the simulated Kobuki both speak, split as kobuki_core splits it.

- :mod:`~qbotd.codecs.kobuki.framing`: ``AA 55 | LEN | PAYLOAD | CS`` and the state-machine
  :class:`PacketParser`; :mod:`~qbotd.codecs.kobuki.ids`: sub-payload ids;
- :mod:`~qbotd.codecs.kobuki.commands`: every command (host → base), encoded and decoded;
- :mod:`~qbotd.codecs.kobuki.packets`: one module per feedback sub-payload (base → host), and
  :mod:`~qbotd.codecs.kobuki.feedback`: a packet decoded into them;
- :mod:`~qbotd.codecs.kobuki.units`: ticks, gyro digits, battery, the (v, ω) ↔ (speed, radius) rules.

This module is the codec's interface (``from qbotd.codecs import kobuki as p``; ``p.frame(…)``,
``p.decode_feedback(…)``).  Everything here is pure (no I/O, no clocks): the transport feeds bytes
in, the base and the simulated Kobuki consume the decoded dataclasses.
"""

from qbotd.codecs.kobuki.commands import (
    POWER_RAILS,
    BaseControl,
    Command,
    GetControllerGain,
    GpOutput,
    GpOutputCommand,
    RequestExtra,
    RequestExtraCommand,
    SetControllerGain,
    Sound,
    SoundSequence,
    SoundSequenceCommand,
    base_control,
    command_packet,
    decode_commands,
    get_controller_gain,
    gp_output,
    led_output,
    request_extra,
    set_controller_gain,
    sound,
    sound_sequence,
    sound_sequence_named,
    velocity_packet,
)
from qbotd.codecs.kobuki.feedback import Charger, Feedback, decode_feedback
from qbotd.codecs.kobuki.framing import (
    HEADER,
    MAX_PAYLOAD,
    PacketParser,
    ParserStats,
    checksum,
    frame,
    iter_sub_payloads,
    sub_payload,
    sub_payloads_tile,
)
from qbotd.codecs.kobuki.ids import CommandId, FeedbackId
from qbotd.codecs.kobuki.packets.basic_sensor_data import BasicSensorData
from qbotd.codecs.kobuki.packets.basic_sensor_data import encode as encode_basic
from qbotd.codecs.kobuki.packets.cliff import CliffAdc
from qbotd.codecs.kobuki.packets.cliff import encode as encode_cliff
from qbotd.codecs.kobuki.packets.controller_info import ControllerInfo
from qbotd.codecs.kobuki.packets.controller_info import encode as encode_controller_info
from qbotd.codecs.kobuki.packets.current import Current
from qbotd.codecs.kobuki.packets.current import encode as encode_current
from qbotd.codecs.kobuki.packets.docking_ir import DockingIr
from qbotd.codecs.kobuki.packets.docking_ir import encode as encode_docking_ir
from qbotd.codecs.kobuki.packets.gp_input import GpInput
from qbotd.codecs.kobuki.packets.gp_input import encode as encode_gp_input
from qbotd.codecs.kobuki.packets.inertial import Inertial
from qbotd.codecs.kobuki.packets.inertial import encode as encode_inertial
from qbotd.codecs.kobuki.packets.raw_gyro import RawGyro
from qbotd.codecs.kobuki.packets.raw_gyro import encode as encode_raw_gyro
from qbotd.codecs.kobuki.packets.unique_id import UniqueId
from qbotd.codecs.kobuki.packets.unique_id import encode as encode_unique_id
from qbotd.codecs.kobuki.packets.version import Version
from qbotd.codecs.kobuki.packets.version import encode as encode_version
from qbotd.codecs.kobuki.units import (
    FIRMWARE_WHEEL_BASE_M,
    GYRO_DEG_PER_DIGIT,
    M_PER_TICK,
    TICKS_PER_M,
    battery_percent,
    speed_radius_to_wheels,
    velocity_to_speed_radius,
)

__all__ = [
    "FIRMWARE_WHEEL_BASE_M", "GYRO_DEG_PER_DIGIT", "HEADER", "MAX_PAYLOAD", "M_PER_TICK", "POWER_RAILS", "TICKS_PER_M",
    "BaseControl", "BasicSensorData", "Charger", "CliffAdc", "Command", "CommandId", "ControllerInfo", "Current",
    "DockingIr", "Feedback", "FeedbackId", "GetControllerGain", "GpInput", "GpOutput", "GpOutputCommand", "Inertial",
    "PacketParser", "ParserStats", "RawGyro", "RequestExtra", "RequestExtraCommand", "SetControllerGain", "Sound",
    "SoundSequence", "SoundSequenceCommand", "UniqueId", "Version",
    "base_control", "battery_percent", "checksum", "command_packet", "decode_commands", "decode_feedback",
    "encode_basic", "encode_cliff", "encode_controller_info", "encode_current", "encode_docking_ir", "encode_gp_input",
    "encode_inertial", "encode_raw_gyro", "encode_unique_id", "encode_version", "frame", "get_controller_gain",
    "gp_output", "iter_sub_payloads", "led_output", "request_extra", "set_controller_gain", "sound", "sound_sequence",
    "sound_sequence_named", "speed_radius_to_wheels", "sub_payload", "sub_payloads_tile", "velocity_packet",
    "velocity_to_speed_radius",
]
