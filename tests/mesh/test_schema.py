"""The wire format: round trips, and every kind of bad message dropped and counted, never raised."""

from __future__ import annotations

import math

import msgspec
from hypothesis import given, settings
from hypothesis import strategies as st

from qbotd.mesh.schema import VERSION, Ack, Command, Inbox, State, TargetReport, encode


def _state(seq: int = 1, boot: int = 7, robot: str = "qbot2", **kw: object) -> State:
    fields: dict[str, object] = dict(
        version=VERSION, robot_id=robot, boot_id=boot, seq=seq, stamp_s=1.5, frame="world",
        x_m=1.0, y_m=-2.0, theta_rad=0.3, linear_mps=0.2, angular_radps=-0.1, point_ahead_m=0.08,
        mode="encircle", target=TargetReport(1.4, 0.5, 0.5, 0.01, 0.0, 0.02),
    )
    fields.update(kw)
    return State(**fields)  # type: ignore[arg-type]


def test_round_trip_and_order() -> None:
    inbox = Inbox("qbot1")
    assert inbox.accept(encode(_state(1))) == _state(1)
    assert inbox.accept(encode(_state(1))) is None  # replay
    assert inbox.accept(encode(_state(0))) is None  # older
    assert inbox.accept(encode(_state(2))) == _state(2)
    assert inbox.accept(encode(_state(1, boot=8))) is not None  # restarted robot: fresh sequence
    assert inbox.dropped == {"out_of_order": 2}


def test_each_drop_reason_is_counted() -> None:
    inbox = Inbox("qbot1", max_bytes=300)
    assert inbox.accept(b"\xff\x00garbage") is None
    assert inbox.accept(encode(_state()) + b"x" * 400) is None
    wrong_version = msgspec.msgpack.encode(["state", VERSION + 1, "qbot2", 1])
    assert inbox.accept(wrong_version) is None
    assert inbox.accept(encode(_state(x_m=math.nan))) is None  # NaN fails the range check
    assert inbox.accept(encode(_state(robot="qbot1"))) is None  # our own echo
    bad_cov = _state(target=TargetReport(1.0, 0, 0, 0.01, 0.5, 0.01))
    assert inbox.accept(encode(bad_cov)) is None
    assert inbox.accept(encode(Ack(VERSION, "qbot2", 1, True)), expect=State) is None
    assert inbox.dropped == {"malformed": 3, "oversized": 1, "version": 1, "self": 1, "unexpected": 1}
    assert inbox.accepted == 0


def test_command_round_trip() -> None:
    inbox = Inbox("qbot1")
    cmd = Command(VERSION, "qbot3", 4, 2.0, "set_mode", "encircle")
    assert inbox.accept(encode(cmd), expect=Command) == cmd


def test_a_sender_that_is_not_a_robot_id_is_malformed() -> None:
    # The sender names the mode change's cause ("mesh: <sender>"), which reaches logs and systemd's
    # STATUS=: in plain mode nothing else ties it to a robot, so it must at least be an id.
    inbox = Inbox("qbot1")
    for sender in ("x\nSTOPPING=1", "QBOT3", "", "qbot3 ; rm"):
        assert inbox.accept(encode(Command(VERSION, sender, 5, 2.0, "stop")), expect=Command) is None
        assert inbox.accept(encode(Ack(VERSION, sender, 5, True)), expect=Ack) is None
    assert inbox.dropped == {"malformed": 8}


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_random_bytes_never_raise(data: bytes) -> None:
    inbox = Inbox("qbot1")
    result = inbox.accept(data)
    assert result is None or isinstance(result, (State, Command, Ack))
    assert inbox.accepted + inbox.dropped_total == 1


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 10_000), st.integers(0, 255))
def test_mutated_messages_never_raise(pos: int, byte: int) -> None:
    payload = bytearray(encode(_state()))
    payload[pos % len(payload)] = byte
    inbox = Inbox("qbot1")
    message = inbox.accept(bytes(payload))
    if isinstance(message, State):  # whatever survives decoding is within the schema's ranges
        assert all(math.isfinite(v) for v in (message.x_m, message.y_m, message.stamp_s))


DEEP = b"\x91" * 3000 + b"\xc0"


def test_deeply_nested_payload_is_dropped_not_raised() -> None:
    inbox = Inbox("qbot1")
    assert inbox.accept(DEEP) is None
    assert inbox.dropped["malformed"] == 1
