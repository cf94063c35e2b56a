"""Kobuki feedback (base → host): one packet decoded into the sub-payloads it carried."""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from qbotd.codecs.kobuki.framing import iter_sub_payloads, sub_payloads_tile
from qbotd.codecs.kobuki.ids import FeedbackId
from qbotd.codecs.kobuki.packets import (
    basic_sensor_data,
    cliff,
    controller_info,
    current,
    docking_ir,
    gp_input,
    inertial,
    raw_gyro,
    unique_id,
    version,
)
from qbotd.codecs.kobuki.packets.basic_sensor_data import BasicSensorData
from qbotd.codecs.kobuki.packets.cliff import CliffAdc
from qbotd.codecs.kobuki.packets.controller_info import ControllerInfo
from qbotd.codecs.kobuki.packets.current import Current
from qbotd.codecs.kobuki.packets.docking_ir import DockingIr
from qbotd.codecs.kobuki.packets.gp_input import GpInput
from qbotd.codecs.kobuki.packets.inertial import Inertial
from qbotd.codecs.kobuki.packets.raw_gyro import RawGyro
from qbotd.codecs.kobuki.packets.unique_id import UniqueId
from qbotd.codecs.kobuki.packets.version import Version


class Charger(enum.IntEnum):
    DISCHARGING = 0
    DOCK_CHARGED = 2
    DOCK_CHARGING = 6
    ADAPTER_CHARGED = 18
    ADAPTER_CHARGING = 22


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


_DECODERS: dict[int, tuple[str, Callable[[bytes], Any]]] = {
    FeedbackId.BASIC_SENSOR_DATA: ("basic", basic_sensor_data.decode),
    FeedbackId.DOCKING_IR: ("docking_ir", docking_ir.decode),
    FeedbackId.INERTIAL: ("inertial", inertial.decode),
    FeedbackId.CLIFF: ("cliff", cliff.decode),
    FeedbackId.CURRENT: ("current", current.decode),
    FeedbackId.HARDWARE_VERSION: ("hardware_version", lambda data: version.decode(data, "hardware")),
    FeedbackId.FIRMWARE_VERSION: ("firmware_version", lambda data: version.decode(data, "firmware")),
    FeedbackId.RAW_GYRO: ("raw_gyro", raw_gyro.decode),
    FeedbackId.GP_INPUT: ("gp_input", gp_input.decode),
    FeedbackId.UNIQUE_ID: ("unique_id", unique_id.decode),
    FeedbackId.CONTROLLER_INFO: ("controller_info", controller_info.decode),
}
"""Sub-payload id → (the Feedback field it fills, its packet's decoder)."""


def decode_feedback(payload: bytes) -> Feedback:
    """Decode every sub-payload of a feedback packet; never raises on bad content."""
    out = Feedback()
    for sub_id, data in iter_sub_payloads(payload):
        entry = _DECODERS.get(sub_id)
        if entry is None:
            out.unknown.append(sub_id)
            continue
        name, decode = entry
        packet = decode(data)
        if packet is None:
            out.malformed.append(sub_id)
        else:
            setattr(out, name, packet)
    if not sub_payloads_tile(payload):
        out.malformed.append(-1)
    return out
