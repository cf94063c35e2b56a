"""Review finding: a payload nested deeper than Python's recursion limit raised RecursionError out of
the decoders (mesh inbox, world server) instead of being dropped and counted."""

from __future__ import annotations

import math

import msgspec
import pytest

from qbotd.core.robot import DriverLimits
from qbotd.mesh.schema import Inbox
from qbotd.world.world import World
from qbotd.worldio import wire
from qbotd.worldio.server import WorldServer

DEEP = b"\x91" * 3000 + b"\xc0"
"""A MessagePack array nested 3000 deep (3 kB, under the size limit): deeper than Python's
recursion limit when decoded untyped."""


def test_deeply_nested_request_gets_an_error_reply() -> None:
    server = WorldServer(World.from_file("demo"), "tcp://127.0.0.1:0", lockstep=True)
    reply = server.handle(b"\x81\xa1v" + DEEP)
    assert isinstance(reply, wire.Error) and reply.code == "malformed"
    assert server.malformed == 1


def test_deeply_nested_payload_is_dropped_not_raised() -> None:
    inbox = Inbox("qbot1")
    assert inbox.accept(DEEP) is None
    assert inbox.dropped["malformed"] == 1


@pytest.mark.parametrize("field", ["wheel_base_m", "max_wheel_speed_mps", "command_timeout_s"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_hello_with_unusable_limits_is_refused_and_the_world_keeps_running(field: str, value: float) -> None:
    """Zero, negative or non-finite limits reached the physics (a division by the wheel base
    or the top speed raised ZeroDivisionError out of the server on the next step).  Decoding
    the hello validates DriverLimits' ranges, so the reply names the offending key."""
    server = WorldServer(World.from_file("demo"), "tcp://127.0.0.1:0", lockstep=True)
    limits = msgspec.structs.replace(DriverLimits(), **{field: value})
    reply = server.handle(wire.encode(wire.Hello(robot="qbot1", limits=limits)))
    assert isinstance(reply, wire.Error) and reply.code == "malformed"
    assert f"limits.{field}" in reply.message
    assert server.malformed == 1
    assert isinstance(server.handle(wire.encode(wire.VelocityCommand(robot="qbot1", linear_mps=0.3, angular_radps=0.5))), wire.Ok)
    assert isinstance(server.handle(wire.encode(wire.Step(dt_s=1.0))), wire.Ok)
    pose = server.world.pose("qbot1")
    assert math.isfinite(pose.x_m) and math.isfinite(pose.theta_rad) and pose.theta_rad != 0.0
