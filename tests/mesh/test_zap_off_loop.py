"""CURVE handshakes are authenticated off the control loop (real sockets on loopback).

Before, the ZAP handler ran on the daemon's event loop: a flood of handshakes from strangers
(1000/s) tripled the daemon's CPU and delayed control ticks, and no handshake could complete while
the loop was busy.  Now it runs in its own thread, and strangers are refused on a short path.
"""

from __future__ import annotations

import asyncio
import threading
import time
from pathlib import Path

import zmq
import zmq.utils.monitor

from qbotd.config.fleet import load_fleet_config
from qbotd.mesh import keys
from qbotd.mesh.node import MeshNode
from qbotd.testing.mesh import write_fleet


def _handshake(endpoint: str, pair: keys.KeyPair, server_key: bytes, timeout_s: float) -> float | None:
    """Connect a DEALER with ``pair``; the time.monotonic of its HANDSHAKE_SUCCEEDED, or None."""
    ctx = zmq.Context()
    try:
        dealer = ctx.socket(zmq.DEALER)
        dealer.linger = 0
        dealer.curve_secretkey, dealer.curve_publickey, dealer.curve_serverkey = pair.secret, pair.public, server_key
        monitor = dealer.get_monitor_socket()
        dealer.connect(endpoint)
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            if monitor.poll(int(left * 1000)):
                event = zmq.utils.monitor.recv_monitor_message(monitor)
                if event["event"] == zmq.EVENT_HANDSHAKE_SUCCEEDED:
                    return time.monotonic()
        return None
    finally:
        ctx.destroy(linger=0)


async def test_a_handshake_completes_while_the_event_loop_is_busy(tmp_path: Path) -> None:
    fleet = load_fleet_config(write_fleet(tmp_path, ["qbot1", "qbot2"]))
    kd = tmp_path / "keys"
    node = MeshNode("qbot1", fleet, keys_dir=kd)
    await node.start()
    task = asyncio.create_task(node.run())
    try:
        await asyncio.sleep(0.2)
        server_key = keys.fleet_public_keys(fleet, kd)["qbot1"]
        result: list[float | None] = []
        peer = threading.Thread(
            target=lambda: result.append(_handshake(fleet.member("qbot1").router, keys.load_pair(kd, "qbot2"), server_key, 5.0))
        )
        strangers_dir = tmp_path / "strangers"
        keys.generate(strangers_dir, ["qbot2"])  # a key the fleet does not trust
        stranger = threading.Thread(
            target=lambda: _handshake(fleet.member("qbot1").router, keys.load_pair(strangers_dir, "qbot2"), server_key, 1.0)
        )
        stranger.start()
        peer.start()
        time.sleep(1.5)  # the event loop is blocked (a stuck callback, a flood of work)
        blocked_until = time.monotonic()
        peer.join(10)
        stranger.join(10)
        assert result and result[0] is not None, "the fleet peer's handshake never completed"
        assert result[0] < blocked_until, "the handshake waited for the event loop"
        counts = node.zap_counts()
        assert counts["denied"] >= 1 and counts["requests"] >= 2
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        await node.stop()
