"""The world server's wire format: versioned msgspec MessagePack messages, one per ZeroMQ frame.

A client (DEALER) sends one request frame; the server (ROUTER) answers with exactly one reply
frame carrying the request's ``id``.  Every request names the protocol version ``v``; a request
that does not decode, or names another version, gets an :class:`Error` reply (``code`` =
``malformed`` / ``version``) and is counted — the server never crashes on input.  Messages are
small: a robot's state is ~300 bytes and a scene snapshot ~1 kB, because each robot renders its
camera locally from the scene.
"""

from __future__ import annotations

from typing import Literal

import msgspec

from qbotd.core.geometry import Pose2D
from qbotd.core.robot import BatteryState, DriverLimits, Odometry, SafetyState
from qbotd.world.scene import Scene

PROTOCOL_VERSION = 1
MAX_STEP_S = 10.0
"""Largest lock-step advance one request may ask for, seconds."""


class _Msg(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True, tag_field="op"):
    """Base for requests and replies: tagged by ``op``."""

    v: int = PROTOCOL_VERSION
    id: int = 0


class Hello(_Msg, frozen=True, tag="hello"):
    """A robot joins: checks its name and gives the world its driver's limits."""

    robot: str
    limits: DriverLimits | None = None


class WheelCommand(_Msg, frozen=True, tag="wheels"):
    robot: str
    left_mps: float
    right_mps: float


class VelocityCommand(_Msg, frozen=True, tag="velocity"):
    robot: str
    linear_mps: float
    angular_radps: float


class StopCommand(_Msg, frozen=True, tag="stop"):
    robot: str


class GetState(_Msg, frozen=True, tag="state"):
    """A robot's sensors; with ``scene`` also what its camera sees (its own body excluded)."""

    robot: str
    scene: bool = False


class Step(_Msg, frozen=True, tag="step"):
    """Lock-step only: advance the world by ``dt_s`` (0 < dt_s ≤ MAX_STEP_S)."""

    dt_s: float


class GetStatus(_Msg, frozen=True, tag="status"):
    pass


Request = Hello | WheelCommand | VelocityCommand | StopCommand | GetState | Step | GetStatus


class Ok(_Msg, frozen=True, tag="ok"):
    world_t_s: float
    lockstep: bool = False


class Welcome(_Msg, frozen=True, tag="welcome"):
    world_t_s: float
    lockstep: bool
    scenario: str
    robots: tuple[str, ...]
    limits: DriverLimits


class State(_Msg, frozen=True, tag="state_reply"):
    world_t_s: float
    lockstep: bool
    pose: Pose2D
    odometry: Odometry
    safety: SafetyState
    battery: BatteryState
    wheels_mps: tuple[float, float] = (0.0, 0.0)
    """Achieved (left, right) rim speeds."""
    command_mps: tuple[float, float] = (0.0, 0.0)
    """Commanded (left, right) rim speeds after saturation (zero once the watchdog fired)."""
    scene: Scene | None = None


class Status(_Msg, frozen=True, tag="status_reply"):
    world_t_s: float
    lockstep: bool
    scenario: str
    requests: int
    malformed: int
    collisions: dict[str, int]
    poses: dict[str, Pose2D]


class Error(_Msg, frozen=True, tag="error"):
    code: Literal["malformed", "version", "unknown_robot", "bad_request", "not_lockstep"]
    message: str


Reply = Ok | Welcome | State | Status | Error

_encoder = msgspec.msgpack.Encoder()
_request_decoder = msgspec.msgpack.Decoder(Request)
_reply_decoder = msgspec.msgpack.Decoder(Reply)


def encode(message: Request | Reply) -> bytes:
    return _encoder.encode(message)


def decode_request(data: bytes) -> Request:
    """Decode a request; raises ``msgspec.DecodeError`` / ``ValidationError`` (or ``RecursionError``
    for deeply nested input) on bad input."""
    return _request_decoder.decode(data)


def decode_reply(data: bytes) -> Reply:
    return _reply_decoder.decode(data)


def request_version(data: bytes) -> int | None:
    """The ``v`` field of a request that failed to decode, if it has one (for a precise error)."""
    try:
        raw = msgspec.msgpack.decode(data)
    except (msgspec.DecodeError, RecursionError):
        return None
    version = raw.get("v") if isinstance(raw, dict) else None
    return version if isinstance(version, int) else None


def request_id(data: bytes) -> int:
    """The ``id`` of an undecodable request (0 if none), so the error reply can be matched."""
    try:
        raw = msgspec.msgpack.decode(data)
    except (msgspec.DecodeError, RecursionError):
        return 0
    rid = raw.get("id") if isinstance(raw, dict) else None
    return rid if isinstance(rid, int) else 0
