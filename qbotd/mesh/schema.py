"""The mesh's wire format: versioned msgspec MessagePack structs, and a decoder that never raises.

Every message is one ZeroMQ frame holding a MessagePack array ``[tag, version, field, …]`` (msgspec
``array_like`` tagged structs: compact, and positional so a field is never silently renamed).  On
PUB/SUB a topic frame precedes it (``b"s"`` for state).  ``VERSION`` is bumped whenever a field is
added, removed or changes meaning; a receiver drops every other version.

Units are SI with the unit in the name; positions and velocities are in the frame named by
``frame`` (``"world"``: the fleet's shared frame, see docs/fleet.md); stamps are seconds on the
fleet clock (the fake world's simulated clock, or wall-synchronised time on hardware).

:class:`Inbox` is the receiving side: it checks size, decodes, validates ranges (NaN/inf are
rejected by the range constraints), and drops stale or replayed messages per sender, counting each
reason in :attr:`Inbox.dropped`.  It is pure (no sockets), so the node, the simulator and the fuzz
tests share it.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Annotated, Literal

import msgspec

from qbotd.core.robot import RobotId

VERSION = 1
STATE_TOPIC = b"s"

_BIG = 1.0e6
Coord = Annotated[float, msgspec.Meta(ge=-_BIG, le=_BIG)]
"""A finite position (m) or velocity (m/s); NaN and inf fail the range check."""
Var = Annotated[float, msgspec.Meta(ge=0.0, le=_BIG)]
Stamp = Annotated[float, msgspec.Meta(ge=-1.0e12, le=1.0e12)]
Angle = Annotated[float, msgspec.Meta(ge=-4.0, le=4.0)]
RobotName = RobotId
SHORT_MAX = 32
"""Longest robot id, mode name or sender a message may carry (characters)."""
Short = Annotated[str, msgspec.Meta(max_length=SHORT_MAX)]
Text = Annotated[str, msgspec.Meta(max_length=256)]
Seq = Annotated[int, msgspec.Meta(ge=0, le=2**63 - 1)]
Frame = Literal["world", "odom"]


class TargetReport(msgspec.Struct, frozen=True, array_like=True):
    """A target position in ``frame`` with its 2×2 covariance (m²), observed at ``stamp_s``.

    ``vx_mps``/``vy_mps`` are 0 for a single observation; a fused estimate carries its velocity.
    """

    stamp_s: Stamp
    x_m: Coord
    y_m: Coord
    var_xx_m2: Var
    var_xy_m2: Coord
    var_yy_m2: Var
    vx_mps: Coord = 0.0
    vy_mps: Coord = 0.0


class State(msgspec.Struct, frozen=True, array_like=True, tag="state"):
    """What every robot publishes at ``mesh.rate_hz``: who, where, doing what, seeing what.

    ``boot_id`` is random per process start, so a restarted robot's ``seq`` (which restarts at 0) is
    not taken for a replay.  ``target`` is this robot's own latest observation (not its fused
    estimate: observations are independent, estimates are not, so only observations are fused);
    ``estimate`` is its fused estimate, for status and diagnostics.  ``point_ahead_m`` is the
    signed distance of the point its safety layer controls (negative: it drives in reverse), so
    every robot's barrier constrains the same pairs of points.
    """

    version: int
    robot_id: RobotName
    boot_id: Seq
    seq: Seq
    stamp_s: Stamp
    frame: Frame
    x_m: Coord
    y_m: Coord
    theta_rad: Angle
    linear_mps: Coord
    angular_radps: Coord
    point_ahead_m: Coord
    mode: Short
    target: TargetReport | None = None
    estimate: TargetReport | None = None


class Command(msgspec.Struct, frozen=True, array_like=True, tag="cmd"):
    """A directed message (ROUTER/DEALER), e.g. an operator asking one robot to change mode.

    ``kind``: ``"set_mode"`` (``mode`` names the mode), ``"stop"``, or ``"ping"``.  ``seq`` counts
    up from 1 per sender session and ``boot_id`` names the session (random per node, like a
    state's), so a receiver orders one sender's commands by its own counter, never by a clock: a
    sender whose clock ran ahead cannot make later commands (from it or anyone reusing its id)
    look old.  ``boot_id`` 0 is a sender of the earlier schema (ordered by ``seq`` alone).
    """

    version: int
    sender: RobotName
    seq: Seq
    stamp_s: Stamp
    kind: Literal["set_mode", "stop", "ping"]
    mode: Short = ""
    boot_id: Seq = 0


class Ack(msgspec.Struct, frozen=True, array_like=True, tag="ack"):
    """The reply to a :class:`Command`: ``seq`` echoes the command's, ``ok`` and a reason."""

    version: int
    sender: RobotName
    seq: Seq
    ok: bool
    detail: Text = ""


Message = State | Command | Ack

_encoder = msgspec.msgpack.Encoder()
_decoder = msgspec.msgpack.Decoder(Message)


def encode(message: Message) -> bytes:
    """Serialise one message (MessagePack bytes)."""
    return _encoder.encode(message)


DropReason = Literal["oversized", "malformed", "version", "out_of_order", "unexpected", "impersonation", "self"]


def drop_reason_for(payload: bytes, tags: tuple[str, ...] = ("state", "cmd", "ack"), version: int = VERSION) -> Literal["malformed", "version"]:
    """Tell a message of another ``version`` (one of ``tags``) from a malformed one (failure path only)."""
    try:
        generic = msgspec.msgpack.decode(payload)
    except (msgspec.DecodeError, RecursionError):  # deep nesting fits in a few kB
        return "malformed"
    if (
        isinstance(generic, list)
        and len(generic) >= 2
        and generic[0] in tags
        and isinstance(generic[1], int)
        and not isinstance(generic[1], bool)
        and generic[1] != version
    ):
        return "version"
    return "malformed"


@dataclass(slots=True)
class _Sender:
    boot_id: int
    seq: int


class Inbox:
    """Decode, validate and de-duplicate incoming messages; count everything dropped.

    ``accept`` returns the message, or ``None`` after counting the reason in ``dropped``.
    Order is tracked per sender id and boot (states and commands: a session id random per
    sender process): a ``seq`` at or below the last accepted one from the same boot is dropped as
    ``out_of_order``; a new ``boot_id`` starts a fresh sequence.
    """

    def __init__(self, own_id: str, max_bytes: int = 4096) -> None:
        self.own_id = own_id
        self.max_bytes = max_bytes
        self.dropped: Counter[str] = Counter()
        self.accepted = 0
        self._senders: dict[tuple[str, str], _Sender] = {}

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())

    def decode(self, payload: bytes) -> Message | None:
        """Size check, decode and validate; ``None`` (counted) when unusable."""
        if len(payload) > self.max_bytes:
            self.dropped["oversized"] += 1
            return None
        try:
            message = _decoder.decode(payload)
        except (msgspec.DecodeError, msgspec.ValidationError, RecursionError):
            self.dropped[drop_reason_for(payload)] += 1
            return None
        if message.version != VERSION:
            self.dropped["version"] += 1
            return None
        if isinstance(message, State) and not _covariances_valid(message):
            self.dropped["malformed"] += 1
            return None
        return message

    def accept(self, payload: bytes, expect: type[Message] | None = None) -> Message | None:
        """Decode ``payload`` and apply the ordering rules; ``expect`` restricts the type."""
        message = self.decode(payload)
        if message is None:
            return None
        return self.accept_decoded(message, expect)

    def accept_decoded(self, message: Message, expect: type[Message] | None = None) -> Message | None:
        """The ordering rules of :meth:`accept` for a message already decoded by :meth:`decode`."""
        if expect is not None and not isinstance(message, expect):
            self.dropped["unexpected"] += 1
            return None
        if isinstance(message, State):
            sender = message.robot_id
            boot = message.boot_id
        elif isinstance(message, Command):
            sender = message.sender
            boot = message.boot_id
        else:
            sender = message.sender
            boot = 0
        if sender == self.own_id and isinstance(message, State):
            self.dropped["self"] += 1
            return None
        key = (type(message).__name__, sender)
        last = self._senders.get(key)
        if last is None:
            self._senders[key] = _Sender(boot, message.seq)
        elif last.boot_id == boot and message.seq <= last.seq:
            self.dropped["out_of_order"] += 1
            return None
        else:
            last.boot_id, last.seq = boot, message.seq
        self.accepted += 1
        return message

    def forget(self, sender: str) -> None:
        """Forget a sender's sequence (it was lost; whatever it says next starts afresh)."""
        for key in [k for k in self._senders if k[1] == sender]:
            del self._senders[key]


def _covariances_valid(state: State) -> bool:
    for report in (state.target, state.estimate):
        if report is None:
            continue
        det = report.var_xx_m2 * report.var_yy_m2 - report.var_xy_m2**2
        if not (det >= 0.0 and math.isfinite(det)):
            return False
    return True
