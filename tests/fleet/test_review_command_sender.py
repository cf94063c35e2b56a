"""Review finding: a fleet member sending a command under another member's name was refused, but
only after the inbox had recorded its seq for that name, so a forged seq of 2**62 made the real
member's commands "out of order" (silently dropped) for good.  Real CURVE sockets on loopback."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import zmq
import zmq.asyncio

from qbotd.config.fleet import load_fleet_config
from qbotd.mesh import keys
from qbotd.mesh.node import MeshNode
from qbotd.mesh.schema import VERSION, Ack, Command, Inbox, encode


async def test_a_forged_sender_does_not_lock_out_the_real_one(tmp_path: Path, mesh_tools: Any) -> None:
    fleet = load_fleet_config(mesh_tools.write_fleet(tmp_path, ["qbot1", "qbot2", "qbot3"]))
    kd = tmp_path / "keys"
    node = MeshNode("qbot1", fleet, keys_dir=kd)
    await node.start()
    task = asyncio.create_task(node.run())
    ctx = zmq.asyncio.Context()
    dealer = ctx.socket(zmq.DEALER)
    dealer.linger = 0
    pair = keys.load_pair(kd, "qbot3")  # authenticated as qbot3, claims to be qbot2
    dealer.curve_secretkey, dealer.curve_publickey = pair.secret, pair.public
    dealer.curve_serverkey = keys.fleet_public_keys(fleet, kd)["qbot1"]
    dealer.connect(fleet.member("qbot1").router)
    real = MeshNode("qbot2", fleet, keys_dir=kd, listen_only=True)
    await real.start()
    try:
        await dealer.send(encode(Command(VERSION, "qbot2", 2**62, 0.0, "ping")))
        assert await dealer.poll(3000)
        refused = Inbox("qbot3").decode(await dealer.recv())
        assert isinstance(refused, Ack) and not refused.ok
        ack = await real.send_command("qbot1", "ping", timeout_s=3.0)
        assert ack is not None and ack.ok
        assert node.command_inbox.dropped["out_of_order"] == 0
    finally:
        await real.stop()
        ctx.destroy(linger=0)
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        await node.stop()
