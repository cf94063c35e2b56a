"""A forged beacon that copies a member's public key but points at a publisher holding another key:
the node dials it, the CURVE handshake fails, nothing it publishes is heard, the live link to the
real robot stays, and the dead link is closed once the real robot announces itself again.
Real UDP beacons and CURVE sockets on loopback, in one process."""

from __future__ import annotations

import asyncio
import random
import socket
from pathlib import Path

import zmq
import zmq.asyncio

from qbotd.config.fleet import load_fleet_config
from qbotd.mesh import keys
from qbotd.mesh.beacon import BEACON_VERSION, Beacon, encode_beacon
from qbotd.mesh.node import LocalState, MeshNode
from qbotd.mesh.schema import STATE_TOPIC, VERSION, State, encode


def _fleet(tmp: Path, port: int, name: str) -> Path:
    path = tmp / "fleet.toml"
    path.write_text(
        f'[mesh]\npeer_timeout_s = 0.5\n[discovery]\nenabled = true\nfleet_name = "{name}"\nport = {port}\n'
        f'interval_s = 0.2\n'
        + "".join(f'[[robots]]\nid = "{r}"\npub = "tcp://127.0.0.1:*"\nrouter = "tcp://127.0.0.1:*"\n'
                  for r in ("qbot1", "qbot2"))
    )
    keys.generate(tmp / "keys", ["qbot1", "qbot2"])
    return path


async def test_forged_beacon_cannot_cut_or_replace_a_live_peer(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    name = f"t{random.getrandbits(40):x}"
    fleet = load_fleet_config(_fleet(tmp_path, port, name))
    kd = tmp_path / "keys"
    loop = asyncio.get_running_loop()
    node = MeshNode("qbot1", fleet, keys_dir=kd)
    heard: list[State] = []
    node.listeners.append(lambda st, _now: heard.append(st))
    genuine = MeshNode("qbot2", fleet, keys_dir=kd, state=lambda: LocalState(loop.time(), 1.0, 1.0, 0.0))
    for n in (node, genuine):
        await n.start()
    tasks = [asyncio.create_task(n.run()) for n in (node, genuine)]
    keys.generate(tmp_path / "rogue", ["qbot2"])
    rogue = keys.load_pair(tmp_path / "rogue", "qbot2")
    ctx = zmq.asyncio.Context()
    pub = ctx.socket(zmq.PUB)
    pub.linger = 0
    pub.curve_secretkey, pub.curve_publickey, pub.curve_server = rogue.secret, rogue.public, True
    rogue_port = pub.bind_to_random_port("tcp://127.0.0.1")
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1"))
    try:
        for _ in range(200):
            await asyncio.sleep(0.02)
            if node.peers.alive(node.now()):
                break
        assert [p.robot_id for p in node.peers.alive(node.now())] == ["qbot2"]
        real_key = keys.load_pair(kd, "qbot2").public.decode()
        forged_at = f"tcp://127.0.0.1:{rogue_port}"
        for k in range(40):  # 1.2 s of forged beacons (a fresh boot id each: they all look like moves)
            beacon = Beacon(BEACON_VERSION, name, "qbot2", 1000 + k, 1, forged_at, forged_at, real_key)
            udp.sendto(encode_beacon(beacon), (fleet.discovery.address, port))
            await pub.send_multipart([STATE_TOPIC, encode(
                State(VERSION, "qbot2", 5, k + 1, loop.time(), "world", -5.0, -5.0, 0.0, 0.0, 0.0, 0.0, "x"))])
            await asyncio.sleep(0.03)
        assert any(forged_at in link.endpoints for link in node._links)  # it did dial the forged endpoint
        assert heard and all(st.x_m == 1.0 for st in heard)  # but heard only the genuine robot
        assert [p.robot_id for p in node.peers.alive(node.now())] == ["qbot2"]
        count = len(heard)
        await asyncio.sleep(0.3)
        assert len(heard) > count  # the live link was not cut
        for _ in range(100):  # the genuine beacon wins back; the silent forged link is closed
            await asyncio.sleep(0.05)
            if all(forged_at not in link.endpoints for link in node._links):
                break
        assert all(forged_at not in link.endpoints for link in node._links)
        assert node.pub_endpoints["qbot2"] == genuine.pub_endpoint
    finally:
        udp.close()
        ctx.destroy(linger=0)
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        for n in (node, genuine):
            await n.stop()
