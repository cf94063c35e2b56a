"""The Kobuki protocol's sub-payload ids: commands (host → base) and feedback (base → host)."""

from __future__ import annotations

import enum


class CommandId(enum.IntEnum):
    BASE_CONTROL = 1
    SOUND = 3
    SOUND_SEQUENCE = 4
    REQUEST_EXTRA = 9
    GENERAL_PURPOSE_OUTPUT = 12
    SET_CONTROLLER_GAIN = 13
    GET_CONTROLLER_GAIN = 14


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
