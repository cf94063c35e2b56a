"""Commands from a sender whose clock ran ahead must not block later commands.

Before, a command's ``seq`` was the sender's wall clock in µs at start: one ``qbotd fleet mode``
run with a clock 60 s ahead made every later command under that name "out of order" (dropped,
unanswered) for a minute.  Now each sender session has its own boot id and counts from 1.  The
receiver is a real ``qbotd.mesh.standalone`` process on loopback; the senders are two sessions of
the same robot id, as two CLI invocations would be.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest

from qbotd.config.fleet import load_fleet_config
from qbotd.mesh.node import MeshNode
from qbotd.testing.mesh import MeshProcess, write_fleet

pytestmark = pytest.mark.slow


async def _ping_once(fleet_path: Path, keys_dir: Path) -> Any:
    node = MeshNode("qbot2", load_fleet_config(fleet_path), keys_dir=keys_dir, listen_only=True)
    await node.start()
    try:
        return await node.send_command("qbot1", "ping", timeout_s=3.0)
    finally:
        await node.stop()


async def test_a_sender_with_its_clock_ahead_does_not_block_later_commands(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fleet_path = write_fleet(tmp_path, ["qbot1", "qbot2"])
    receiver = MeshProcess(fleet_path, "qbot1")
    try:
        receiver.wait_for(lambda m: m["event"] == "started", 15)
        real_ns, real_time = time.time_ns, time.time
        monkeypatch.setattr(time, "time_ns", lambda: real_ns() + 60 * 10**9)
        monkeypatch.setattr(time, "time", lambda: real_time() + 60.0)
        ahead = await _ping_once(fleet_path, tmp_path / "keys")
        assert ahead is not None and ahead.ok
        monkeypatch.undo()
        for _ in range(2):  # the clock is right again: both answered
            ack = await _ping_once(fleet_path, tmp_path / "keys")
            assert ack is not None and ack.ok, "a later command was dropped as out of order"
    finally:
        receiver.stop()
