"""10 000 random and mutated messages into a node's SUB and ROUTER over real CURVE sockets: the
node keeps running, counts every bad one, and its target estimate is unaffected."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest
import zmq
import zmq.asyncio

from qbotd.config.fleet import load_fleet_config
from qbotd.fleet.knowledge import FleetKnowledge
from qbotd.mesh import keys
from qbotd.mesh.node import LocalState, MeshNode
from qbotd.mesh.schema import STATE_TOPIC, VERSION, Ack, Command, State, TargetReport, encode
from qbotd.testing.mesh import write_fleet

pytestmark = pytest.mark.slow

N_SUB = 5000
N_ROUTER = 5000


def _mutations(rng: np.random.Generator, valid: bytes, n: int) -> list[list[bytes]]:
    out: list[list[bytes]] = []
    for k in range(n):
        kind = k % 4
        if kind == 0:
            out.append([bytes(rng.integers(0, 256, int(rng.integers(0, 200)), dtype=np.uint8))])
        elif kind == 1:
            b = bytearray(valid)
            for _ in range(int(rng.integers(1, 4))):
                b[int(rng.integers(0, len(b)))] = int(rng.integers(0, 256))
            out.append([bytes(b)])
        elif kind == 2:
            out.append([valid[: int(rng.integers(0, len(valid)))]])
        else:
            out.append([valid + bytes(int(rng.integers(1, 5000)))])
    return out


async def test_fuzz_sub_and_router(tmp_path: Path) -> None:
    fleet_path = write_fleet(tmp_path, ["qbot1", "qbot2", "qbot3"])
    fleet = load_fleet_config(fleet_path)
    kd = tmp_path / "keys"
    executed: list[Command] = []

    def on_command(cmd: Command) -> Ack:
        executed.append(cmd)
        return Ack(VERSION, "qbot1", cmd.seq, True)

    node = MeshNode("qbot1", fleet, keys_dir=kd, on_command=on_command)
    knowledge = FleetKnowledge("qbot1", peer_timeout_s=5.0)
    from_fuzzer: list[State] = []
    node.listeners.append(knowledge.on_state)
    node.listeners.append(lambda s, now: from_fuzzer.append(s) if s.robot_id == "qbot2" else None)
    loop = asyncio.get_running_loop()
    # The honest peer sees the ball at (1, 2) in every frame.
    honest = MeshNode(
        "qbot3", fleet, keys_dir=kd,
        state=lambda: LocalState(loop.time(), 3.0, 0.0, 0.0, mode="encircle",
                                 target=TargetReport(loop.time(), 1.0, 2.0, 1e-4, 0.0, 1e-4)),
    )
    await node.start()
    await honest.start()
    tasks = [asyncio.create_task(node.run()), asyncio.create_task(honest.run())]
    # The fuzzer holds qbot2's key (a compromised-but-authenticated process is the worst case
    # that still reaches the decoder; an unknown key is refused before, see test_mesh_processes).
    pair = keys.load_pair(kd, "qbot2")
    server = keys.fleet_public_keys(fleet, kd)["qbot1"]
    ctx = zmq.asyncio.Context()
    pub = ctx.socket(zmq.PUB)
    dealer = ctx.socket(zmq.DEALER)
    for s in (pub, dealer):
        s.linger = 0
        s.sndhwm = 0
        s.curve_secretkey, s.curve_publickey = pair.secret, pair.public
    pub.curve_server = True
    pub.bind(fleet.member("qbot2").pub)
    dealer.curve_serverkey = server
    dealer.connect(fleet.member("qbot1").router)
    rng = np.random.default_rng(1234)
    try:
        for _ in range(100):  # wait until the honest peer's estimate is there and SUB is connected
            await asyncio.sleep(0.05)
            await pub.send_multipart([STATE_TOPIC, b"\xc1"])
            if knowledge.estimate(loop.time()) is not None and node.inbox.dropped_total > 0:
                break
        await asyncio.sleep(0.3)  # let the last warm-up frames land before counting
        before = knowledge.estimate(loop.time())
        assert before is not None
        base_dropped = node.inbox.dropped_total
        state = State(VERSION, "qbot2", 5, 10**6, loop.time(), "world", 0.5, 0.5, 0.0, 0.0, 0.0, 0.08, "encircle")
        sub_msgs = _mutations(rng, encode(state), N_SUB)
        cmd = Command(VERSION, "qbot2", 1, 0.0, "ping")
        router_msgs = _mutations(rng, encode(cmd), N_ROUTER)
        for k in range(N_SUB):
            topic = STATE_TOPIC if k % 7 else b"x"
            await pub.send_multipart([topic, *sub_msgs[k]])
            await dealer.send_multipart(router_msgs[k] if k % 9 else [b"a", b"b", b"c"])
            if k % 50 == 0:
                await asyncio.sleep(0.005)
        for _ in range(200):
            await asyncio.sleep(0.02)
            sub_seen = node.inbox.dropped_total - base_dropped + len(from_fuzzer)
            router_seen = node.command_inbox.dropped_total + node.stats.commands
            if sub_seen >= N_SUB and router_seen >= N_ROUTER:
                break
        # Every message was either dropped and counted, or was a valid state/ping (accounted).
        assert node.inbox.dropped_total - base_dropped + len(from_fuzzer) == N_SUB
        assert node.command_inbox.dropped_total + node.stats.commands == N_ROUTER
        assert node.inbox.dropped_total - base_dropped > N_SUB * 0.7
        assert all(c.kind == "ping" for c in executed)
        assert all(s.target is None for s in from_fuzzer)
        # Still running and still answering.
        assert all(not t.done() for t in tasks)
        after = knowledge.estimate(loop.time())
        assert after is not None
        assert abs(after.x_m - 1.0) < 0.01 and abs(after.y_m - 2.0) < 0.01
        good = MeshNode("qbot3", fleet, keys_dir=kd, listen_only=True)
        await good.start()
        try:
            ack = await good.send_command("qbot1", "ping", timeout_s=3.0)
            assert ack is not None and ack.ok
        finally:
            await good.stop()
    finally:
        ctx.destroy(linger=0)
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        await node.stop()
        await honest.stop()
