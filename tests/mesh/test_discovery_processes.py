"""Discovery with real processes on loopback: mesh nodes that know no peer endpoint (each one's
fleet file lists only itself, on a random port) find each other by UDP beacons and exchange
state; a restarted robot on a new port is reconnected; untrusted, forged and fuzzed beacons are
dropped and counted; ``qbotd fleet status``/``mode`` find the robots the same way.

Each test uses its own UDP port and fleet name, so tests running side by side do not mix."""

from __future__ import annotations

import json
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from qbotd.mesh import keys
from qbotd.mesh.beacon import BEACON_VERSION, Beacon, encode_beacon
from qbotd.testing.mesh import MeshProcess

pytestmark = pytest.mark.slow

IDS = ["qbot1", "qbot2", "qbot3"]


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def write_solo_fleets(tmp: Path, ids: list[str], address: str, security: str = "curve") -> tuple[dict[str, Path], str, int]:
    """One fleet file per robot that lists only that robot (any free port), discovery on."""
    port, name = _free_udp_port(), f"t{random.getrandbits(40):x}"
    if security == "curve":
        keys.generate(tmp / "keys", ids, force=True)
    paths: dict[str, Path] = {}
    for rid in ids:
        (tmp / rid).mkdir()
        paths[rid] = tmp / rid / "fleet.toml"
        paths[rid].write_text(
            f'[mesh]\nkeys_dir = "../keys"\npeer_timeout_s = 1.0\nsecurity = "{security}"\n'
            f'[discovery]\nenabled = true\nfleet_name = "{name}"\naddress = "{address}"\nport = {port}\n'
            f'allow_plain = {str(security == "plain").lower()}\n'
            f'interval_s = 0.3\n'
            f'[[robots]]\nid = "{rid}"\npub = "tcp://127.0.0.1:*"\nrouter = "tcp://127.0.0.1:*"\n'
        )
    return paths, name, port


def _status_where(proc: Any, predicate: Any, timeout_s: float = 15.0) -> dict[str, Any]:
    return proc.wait_for(lambda m: m["event"] == "status" and predicate(m), timeout_s)  # type: ignore[no-any-return]


def _fuzz(name: str, rng: np.random.Generator, n: int) -> list[bytes]:
    """Random bytes and single-byte mutations of a beacon from an untrusted robot ``rogue``."""
    valid = encode_beacon(Beacon(BEACON_VERSION, name, "rogue", 1, 1, "tcp://127.0.0.1:1", "tcp://127.0.0.1:2",
                                 "x" * 40))
    out = []
    for k in range(n):
        if k % 3 == 0:
            out.append(bytes(rng.integers(0, 256, int(rng.integers(0, 600)), dtype=np.uint8)))
        elif k % 3 == 1:
            b = bytearray(valid)
            b[int(rng.integers(0, len(b)))] = int(rng.integers(0, 256))
            out.append(bytes(b))
        else:
            out.append(valid[: int(rng.integers(0, len(valid)))])
    return out


def _send(datagrams: list[bytes], address: str, port: int) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1"))
        s.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        for i, d in enumerate(datagrams):
            s.sendto(d, (address, port))
            if i % 20 == 19:
                time.sleep(0.005)  # stay far below the receivers' socket buffers


def test_nodes_without_peer_endpoints_find_each_other_and_refuse_bad_beacons(tmp_path: Path) -> None:
    address = "239.255.77.77"
    paths, name, port = write_solo_fleets(tmp_path, IDS, address)
    procs = {rid: MeshProcess(paths[rid], rid, "--report-s", "0.3") for rid in IDS}
    try:
        for rid, p in procs.items():
            others = sorted(set(IDS) - {rid})
            status = _status_where(p, lambda m, o=others: m["alive"] == o)
            assert sorted(status["pub_endpoints"]) == others
        # Forged and fuzzed beacons: untrusted id, qbot2's id with a key nobody trusts (pointing
        # elsewhere), another fleet, and random/mutated datagrams.
        rogue_dir = tmp_path / "rogue"
        keys.generate(rogue_dir, ["qbot2", "rogue"])
        forged = {
            "untrusted": Beacon(BEACON_VERSION, name, "rogue", 1, 1, "tcp://127.0.0.1:1", "tcp://127.0.0.1:2",
                                keys.load_pair(rogue_dir, "rogue").public.decode()),
            "wrong_key": Beacon(BEACON_VERSION, name, "qbot2", 1, 1, "tcp://127.0.0.1:1", "tcp://127.0.0.1:2",
                                keys.load_pair(rogue_dir, "qbot2").public.decode()),
            "fleet": Beacon(BEACON_VERSION, "otherfleet", "qbot2", 1, 1, "tcp://127.0.0.1:1", "tcp://127.0.0.1:2"),
            "version": Beacon(BEACON_VERSION + 1, name, "qbot2", 1, 1, "tcp://127.0.0.1:1", "tcp://127.0.0.1:2"),
        }
        fuzz = _fuzz(name, np.random.default_rng(6), 600)
        before = {rid: _status_where(p, lambda m: True)["beacons"]["dropped"] for rid, p in procs.items()}
        _send([encode_beacon(b) for b in forged.values()] + fuzz, address, port)
        expected = len(forged) + len(fuzz)
        for rid, p in procs.items():
            status = _status_where(
                p, lambda m, b=sum(before[rid].values()): sum(m["beacons"]["dropped"].values()) - b >= expected)
            dropped = status["beacons"]["dropped"]
            assert sum(dropped.values()) - sum(before[rid].values()) == expected  # every one counted once
            for reason in forged:
                assert dropped.get(reason, 0) > before[rid].get(reason, 0), (rid, reason)
            assert "rogue" not in status["pub_endpoints"]
            assert all(ep != "tcp://127.0.0.1:1" for ep in status["pub_endpoints"].values())  # the forged qbot2 one
            others = sorted(set(IDS) - {rid})
            _status_where(p, lambda m, o=others: m["alive"] == o)  # and they still hear each other
        # qbot3 restarts on another random port: the others reconnect to it.
        assert procs["qbot3"].stop(signal.SIGKILL) != 0
        for rid in ("qbot1", "qbot2"):
            procs[rid].wait_for(lambda m: m["event"] == "lost" and m["peer"] == "qbot3", 5)
        procs["qbot3"] = MeshProcess(paths["qbot3"], "qbot3", "--report-s", "0.3")
        new_pub = procs["qbot3"].wait_for(lambda m: m["event"] == "started", 15)["pub"]
        for rid in ("qbot1", "qbot2"):
            procs[rid].wait_for(lambda m: m["event"] == "rejoined" and m["peer"] == "qbot3", 15)
            status = _status_where(procs[rid], lambda m: "qbot3" in m["alive"])
            assert status["pub_endpoints"]["qbot3"] == new_pub
        # The operator's commands discover the robots too (qbot1's fleet file knows only qbot1).
        cli = [sys.executable, "-m", "qbotd", "fleet"]
        out = subprocess.run([*cli, "status", "--fleet", str(paths["qbot1"]), "--as", "qbot1", "--json"],
                             capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stderr
        result = json.loads(out.stdout)
        assert {r["id"] for r in result["peers"] if r["alive"]} == set(IDS)
        assert result["discovered"] == IDS
        mode = subprocess.run([*cli, "mode", "qbot2", "stopped", "--fleet", str(paths["qbot1"]), "--as", "qbot1"],
                              capture_output=True, text=True, timeout=60)
        # the standalone node has no command handler: an answer at all proves the ROUTER was found
        assert mode.returncode == 1 and "qbot2: refused (no command handler)" in mode.stdout, mode.stderr
    finally:
        codes = {rid: p.stop() for rid, p in procs.items()}
    assert codes["qbot1"] == 0 and codes["qbot2"] == 0


def test_broadcast_on_loopback_in_plain_mode(tmp_path: Path) -> None:
    """The other transport (a broadcast to 127.255.255.255, the port shared with SO_REUSEPORT) and
    plain mode's shared SUB socket, which re-dials a restarted robot's new port too."""
    paths, _name, _port = write_solo_fleets(tmp_path, IDS[:2], "127.255.255.255", security="plain")
    procs = {rid: MeshProcess(paths[rid], rid, "--report-s", "0.3") for rid in IDS[:2]}
    try:
        _status_where(procs["qbot1"], lambda m: m["alive"] == ["qbot2"] and m["received"] > 5)
        _status_where(procs["qbot2"], lambda m: m["alive"] == ["qbot1"] and m["received"] > 5)
        assert procs["qbot2"].stop(signal.SIGKILL) != 0
        procs["qbot1"].wait_for(lambda m: m["event"] == "lost" and m["peer"] == "qbot2", 5)
        procs["qbot2"] = MeshProcess(paths["qbot2"], "qbot2", "--report-s", "0.3")
        new_pub = procs["qbot2"].wait_for(lambda m: m["event"] == "started", 15)["pub"]
        procs["qbot1"].wait_for(lambda m: m["event"] == "rejoined" and m["peer"] == "qbot2", 15)
        assert _status_where(procs["qbot1"], lambda m: True)["pub_endpoints"] == {"qbot2": new_pub}
    finally:
        codes = [p.stop() for p in procs.values()]
    assert codes[0] == 0
