"""Review finding: a payload nested deeper than Python's recursion limit raised RecursionError out of
the decoders (mesh inbox, world server) instead of being dropped and counted."""

from __future__ import annotations

from qbotd.mesh.schema import Inbox
from qbotd.world import wire
from qbotd.world.server import WorldServer
from qbotd.world.world import World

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
