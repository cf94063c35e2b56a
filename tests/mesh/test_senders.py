"""A fleet member publishing states under another member's id is dropped and counted on the SUB
side (real CURVE sockets on loopback); the genuine robot still gets through, and the forger's
huge seq does not lock the genuine robot's sequence out.

The publisher's identity on a SUB socket is its CURVE handshake (a SUB is a CURVE client: libzmq
gives its messages no ``User-Id`` — that comes from the ZAP reply on the server side only), so the
node keeps one SUB socket per peer and checks ``robot_id`` against the socket's peer."""

from __future__ import annotations

import asyncio
from pathlib import Path

import zmq
import zmq.asyncio

from qbotd.config.fleet import load_fleet_config
from qbotd.mesh import keys
from qbotd.mesh.node import LocalState, MeshNode
from qbotd.mesh.schema import STATE_TOPIC, VERSION, Ack, Command, Inbox, State, encode
from qbotd.testing.mesh import write_fleet


def test_a_sub_socket_gets_no_user_id_from_curve() -> None:
    """Why the node does not read ``User-Id`` on SUB: the property does not exist there."""
    ctx = zmq.Context()
    try:
        server_public, server_secret = zmq.curve_keypair()
        client_public, client_secret = zmq.curve_keypair()
        pub = ctx.socket(zmq.PUB)
        pub.linger = 0
        pub.curve_secretkey, pub.curve_publickey, pub.curve_server = server_secret, server_public, True
        port = pub.bind_to_random_port("tcp://127.0.0.1")
        sub = ctx.socket(zmq.SUB)
        sub.linger = 0
        sub.curve_secretkey, sub.curve_publickey, sub.curve_serverkey = client_secret, client_public, server_public
        sub.subscribe(b"")
        sub.connect(f"tcp://127.0.0.1:{port}")
        for _ in range(100):
            pub.send(b"x")
            if sub.poll(50):
                break
        frame = sub.recv(copy=False)
        assert frame.get("Socket-Type") == "PUB"  # handshake metadata is there ...
        try:
            user = frame.get("User-Id")
        except zmq.ZMQError:
            user = None
        assert user is None  # ... but no authenticated identity
    finally:
        ctx.destroy(linger=0)


async def test_a_member_cannot_publish_as_another(tmp_path: Path) -> None:
    fleet = load_fleet_config(write_fleet(tmp_path, ["qbot1", "qbot2", "qbot3"]))
    kd = tmp_path / "keys"
    loop = asyncio.get_running_loop()
    node = MeshNode("qbot1", fleet, keys_dir=kd)
    heard: list[State] = []
    node.listeners.append(lambda s, _now: heard.append(s))
    genuine = MeshNode("qbot2", fleet, keys_dir=kd,
                       state=lambda: LocalState(loop.time(), 1.0, 1.0, 0.0, mode="encircle"))
    await node.start()
    tasks = [asyncio.create_task(node.run())]
    # qbot3's key, at qbot3's endpoint, claiming to be qbot2 (a huge seq: it would lock qbot2 out
    # if the inbox recorded it)
    pair = keys.load_pair(kd, "qbot3")
    ctx = zmq.asyncio.Context()
    forger = ctx.socket(zmq.PUB)
    forger.linger = 0
    forger.curve_secretkey, forger.curve_publickey, forger.curve_server = pair.secret, pair.public, True
    forger.bind(fleet.member("qbot3").pub)
    forged = State(VERSION, "qbot2", 5, 2**62, 0.0, "world", -5.0, -5.0, 0.0, 0.0, 0.0, 0.0, "encircle")
    try:
        for _ in range(200):  # until qbot1's SUB to qbot3 is connected and dropping the forgeries
            await forger.send_multipart([STATE_TOPIC, encode(forged)])
            await asyncio.sleep(0.02)
            if node.inbox.dropped["impersonation"] >= 5:
                break
        assert node.inbox.dropped["impersonation"] >= 5
        await genuine.start()
        tasks.append(asyncio.create_task(genuine.run()))
        for _ in range(200):
            await forger.send_multipart([STATE_TOPIC, encode(forged)])
            await asyncio.sleep(0.02)
            if len(heard) >= 10:
                break
        assert len(heard) >= 10
        assert {s.robot_id for s in heard} == {"qbot2"}
        assert all(s.x_m == 1.0 and s.boot_id == genuine.boot_id for s in heard)  # only the genuine one
        assert node.peers.peers["qbot2"].state.x_m == 1.0 and "qbot3" not in node.peers.peers
        assert node.inbox.dropped["out_of_order"] == 0
    finally:
        ctx.destroy(linger=0)
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        await genuine.stop()
        await node.stop()


def test_plain_mode_shares_one_socket_and_checks_membership_only(tmp_path: Path) -> None:
    fleet = load_fleet_config(write_fleet(tmp_path, ["qbot1", "qbot2"], security="plain"))
    node = MeshNode("qbot1", fleet)
    state = State(VERSION, "qbot2", 5, 1, 0.0, "world", 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, "encircle")
    # the socket-level check, as CURVE mode applies it to a socket authenticated as qbot3
    assert node.handle_state_frames([STATE_TOPIC, encode(state)], 1.0, peer="qbot3") is None
    assert node.inbox.dropped == {"impersonation": 1}
    assert node.handle_state_frames([STATE_TOPIC, encode(state)], 1.0) is not None


# Review finding: a fleet member sending a command under another member's name was refused, but
# only after the inbox had recorded its seq for that name, so a forged seq of 2**62 made the real
# member's commands "out of order" (silently dropped) for good.  Real CURVE sockets on loopback.
async def test_a_forged_sender_does_not_lock_out_the_real_one(tmp_path: Path) -> None:
    fleet = load_fleet_config(write_fleet(tmp_path, ["qbot1", "qbot2", "qbot3"]))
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


# Review finding: states from ids outside the fleet were recorded per sender before the membership
# check, so random ids grew the inbox's table without bound.
def _state(robot_id: str, seq: int, stamp_s: float) -> State:
    return State(VERSION, robot_id, 7, seq, stamp_s, "world", 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, "encircle")


def test_states_from_non_members_leave_no_per_sender_record(tmp_path: Path) -> None:
    fleet = load_fleet_config(write_fleet(tmp_path, ["qbot1", "qbot2"], security="plain"))
    node = MeshNode("qbot1", fleet)
    for i in range(500):
        assert node.handle_state_frames([STATE_TOPIC, encode(_state(f"x{i}", 1, 1.0))], 1.0) is None
    assert node.inbox.dropped["unexpected"] == 500
    assert len(node.inbox._senders) == 0
    assert node.handle_state_frames([STATE_TOPIC, encode(_state("qbot2", 1, 1.0))], 1.0) is not None
