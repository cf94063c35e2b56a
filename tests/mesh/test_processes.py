"""Real processes on loopback: liveness (lost after 1 s of silence, rejoin), CURVE refusal."""

from __future__ import annotations

import asyncio
import signal
from pathlib import Path

import pytest
import zmq
import zmq.asyncio

from qbotd.config.fleet import load_fleet_config
from qbotd.mesh import keys
from qbotd.mesh.node import MeshNode
from qbotd.testing.mesh import MeshProcess, write_fleet

pytestmark = pytest.mark.slow


def test_three_processes_see_each_other_lose_and_rejoin(tmp_path: Path) -> None:
    fleet = write_fleet(tmp_path, ["qbot1", "qbot2", "qbot3"])
    procs = {rid: MeshProcess(fleet, rid) for rid in ("qbot1", "qbot2", "qbot3")}
    try:
        for rid, p in procs.items():
            others = sorted(set(procs) - {rid})
            p.wait_for(lambda m, o=others: m["event"] == "status" and m["alive"] == o, 15)
        assert procs["qbot3"].stop(signal.SIGKILL) != 0  # killed, not a clean exit
        for rid in ("qbot1", "qbot2"):
            lost = procs[rid].wait_for(lambda m: m["event"] == "lost" and m["peer"] == "qbot3", 5)
            assert lost["peer"] == "qbot3"
        procs["qbot3"] = MeshProcess(fleet, "qbot3")
        for rid in ("qbot1", "qbot2"):
            procs[rid].wait_for(lambda m: m["event"] == "rejoined" and m["peer"] == "qbot3", 15)
        status = procs["qbot1"].wait_for(lambda m: m["event"] == "status", 5)
        assert status["dropped"].get("out_of_order", 0) == 0  # the new boot id restarted its sequence
    finally:
        codes = {rid: p.stop() for rid, p in procs.items()}
    assert codes["qbot1"] == 0 and codes["qbot2"] == 0  # clean shutdown on SIGTERM


async def test_unknown_key_is_refused(tmp_path: Path) -> None:
    fleet_path = write_fleet(tmp_path, ["qbot1", "qbot2"])
    fleet = load_fleet_config(fleet_path)
    keys_dir = tmp_path / "keys"
    node = MeshNode("qbot1", fleet, keys_dir=keys_dir)
    await node.start()
    task = asyncio.create_task(node.run())
    rogue_dir = tmp_path / "rogue"
    keys.generate(rogue_dir, ["qbot2"])  # same name, key not in the fleet
    rogue = keys.load_pair(rogue_dir, "qbot2")
    server_key = keys.fleet_public_keys(fleet, keys_dir)["qbot1"]
    ctx = zmq.asyncio.Context()
    try:
        dealer = ctx.socket(zmq.DEALER)
        dealer.linger = 0
        dealer.curve_secretkey, dealer.curve_publickey, dealer.curve_serverkey = rogue.secret, rogue.public, server_key
        dealer.connect(fleet.member("qbot1").router)
        sub = ctx.socket(zmq.SUB)
        sub.linger = 0
        sub.curve_secretkey, sub.curve_publickey, sub.curve_serverkey = rogue.secret, rogue.public, server_key
        sub.setsockopt(zmq.SUBSCRIBE, b"")
        sub.connect(fleet.member("qbot1").pub)
        from qbotd.mesh.schema import VERSION, Command, encode

        await dealer.send(encode(Command(VERSION, "qbot2", 1, 0.0, "stop")))
        assert await dealer.poll(1500) == 0  # no answer: the handshake was refused
        assert await sub.poll(500) == 0  # and nothing is published to it
        assert node.stats.commands == 0
        # The genuine key gets through (same code path, so the refusal above is the key's fault).
        good = MeshNode("qbot2", fleet, keys_dir=keys_dir, listen_only=True)
        await good.start()
        try:
            ack = await good.send_command("qbot1", "ping", timeout_s=3.0)
            assert ack is not None and ack.ok and ack.detail == "pong"
        finally:
            await good.stop()
    finally:
        ctx.destroy(linger=0)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        await node.stop()
