"""One corrupted frame must not cut a peer's mesh link for good (real processes on loopback).

libzmq drops a session after a protocol error — here one byte flipped on the wire by a relay that
holds no keys, so CURVE cannot decrypt the frame — and never reconnects by itself.  The node
re-dials a configured peer that has gone silent, so the link comes back.
"""

from __future__ import annotations

import socket
import threading
from pathlib import Path

import pytest

from qbotd.testing.mesh import MeshProcess, write_fleet

pytestmark = pytest.mark.slow


class FlippingRelay:
    """A TCP relay that flips one byte of the publisher → subscriber stream once, when armed."""

    def __init__(self, upstream_port: int) -> None:
        self.upstream_port = upstream_port
        self.listener = socket.socket()
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind(("127.0.0.1", 0))
        self.listener.listen()
        self.port = self.listener.getsockname()[1]
        self.armed = threading.Event()
        self.flipped = threading.Event()
        self.connections = 0
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                down, _ = self.listener.accept()
            except OSError:
                return
            self.connections += 1
            try:
                up = socket.create_connection(("127.0.0.1", self.upstream_port))
            except OSError:  # the publisher is not up yet: the subscriber dials again
                down.close()
                continue
            threading.Thread(target=self._pump, args=(up, down, True), daemon=True).start()
            threading.Thread(target=self._pump, args=(down, up, False), daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket, corrupt: bool) -> None:
        while True:
            try:
                data = src.recv(65536)
            except OSError:
                break
            if not data:
                break
            if corrupt and self.armed.is_set() and not self.flipped.is_set() and len(data) > 16:
                data = data[:-5] + bytes([data[-5] ^ 0x01]) + data[-4:]
                self.flipped.set()
            try:
                dst.sendall(data)
            except OSError:
                break
        for s in (src, dst):
            s.close()

    def close(self) -> None:
        self.listener.close()


def test_a_flipped_byte_on_the_wire_does_not_cut_the_link_for_good(tmp_path: Path) -> None:
    fleet = write_fleet(tmp_path, ["qbot1", "qbot2"], timeout_s=0.5)
    text = fleet.read_text()
    real_pub = next(line for line in text.splitlines() if line.startswith("pub = ") and text.index(line) > text.index('"qbot2"'))
    upstream = int(real_pub.rsplit(":", 1)[1].rstrip('"'))
    relay = FlippingRelay(upstream)
    # qbot1 reaches qbot2's PUB only through the relay; qbot2 binds the real port
    via_relay = tmp_path / "fleet-qbot1.toml"
    via_relay.write_text(text.replace(real_pub, f'pub = "tcp://127.0.0.1:{relay.port}"'))
    procs = {"qbot1": MeshProcess(via_relay, "qbot1"), "qbot2": MeshProcess(fleet, "qbot2")}
    try:
        procs["qbot1"].wait_for(lambda m: m["event"] == "status" and m["alive"] == ["qbot2"], 15)
        relay.armed.set()
        assert relay.flipped.wait(10)
        procs["qbot1"].wait_for(lambda m: m["event"] == "lost" and m["peer"] == "qbot2", 10)
        procs["qbot1"].wait_for(lambda m: m["event"] == "rejoined" and m["peer"] == "qbot2", 15)
        assert relay.connections >= 2  # it dialled again
    finally:
        for p in procs.values():
            p.stop()
        relay.close()
