"""Faults of the daemon's process and of its serial link: the real ``qbotd run --driver qbot2``
against the pty Kobuki.

- a stream with bytes but no valid packet (bad checksums, truncated packets, noise) is a lost
  link: only stops reach the base, status says so, and a bumper pressed meanwhile is acted on;
- a daemon that is frozen (SIGSTOP) or killed (SIGKILL) still leaves the base stopped: the guard
  process writes the zero command.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from qbotd.codecs import kobuki as p
from qbotd.testing.process import DaemonProcess
from qbotd.worldio.kobuki_pty import SimulatedKobuki

ZERO = p.BaseControl(0, 0)


@pytest.fixture
def sim() -> Iterator[SimulatedKobuki]:
    s = SimulatedKobuki()
    s.start()
    yield s
    s.stop()


@pytest.fixture
def daemon(tmp_path: Path, sim: SimulatedKobuki) -> Iterator[DaemonProcess]:
    d = DaemonProcess(tmp_path, sim.device, "none", robot_id="qbot8")
    try:
        d.wait(lambda s: s["ready"], 20.0)
        yield d
    finally:
        if d.proc.poll() is None:
            os.kill(d.proc.pid, signal.SIGCONT)
        d.stop()


def wait_zero_after(sim: SimulatedKobuki, t0: float, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not any(c.arrival_s > t0 and c.command == ZERO for c in sim.base_controls()):
        assert time.monotonic() < deadline, f"no zero command since the fault; last {sim.last_base_control()}"
        time.sleep(0.01)


@pytest.mark.slow
@pytest.mark.parametrize("corruption", ["checksum", "truncate", "noise"])
def test_bytes_without_a_valid_packet_are_a_lost_link(daemon: DaemonProcess, sim: SimulatedKobuki, corruption: str) -> None:
    assert daemon.request("mode", mode="manual")["ok"]
    daemon.drive(0.3, 0.0, 0.6)
    assert sim.last_base_control() != ZERO
    sim.set_corrupt(corruption)
    t0 = time.monotonic()
    status = daemon.wait(lambda s: s["base"]["link"] != "up")
    assert status["base"]["link_bytes"] > 0 or status["base"]["link"] == "lost"
    # the operator keeps asking to drive: refused while the link is down, only stops reach the base
    refused = daemon.request("drive", linear_mps=0.3, angular_radps=0.0)
    assert not refused["ok"] and "link" in refused["error"]
    wait_zero_after(sim, t0)
    sim.set_bumper(0x02)  # pressed while the daemon cannot see it
    time.sleep(0.3)
    late = [c.command for c in sim.base_controls() if c.arrival_s > t0 + 0.3]
    assert late and all(c == ZERO for c in late)
    sim.set_corrupt("")
    status = daemon.wait(lambda s: s["base"]["link"] == "up" and s["safety"]["triggered"])
    assert status["mode"] == "stopped" and status["safety"]["active"] == ["bumper_center"]


@pytest.mark.slow
def test_a_frozen_daemon_leaves_the_base_stopped(daemon: DaemonProcess, sim: SimulatedKobuki) -> None:
    assert daemon.request("mode", mode="manual")["ok"]
    daemon.drive(0.3, 0.0, 0.6)
    assert daemon.status()["base"]["guard_alive"]
    t0 = time.monotonic()
    os.kill(daemon.proc.pid, signal.SIGSTOP)
    try:
        wait_zero_after(sim, t0)
        assert sim.last_base_control() == ZERO
    finally:
        os.kill(daemon.proc.pid, signal.SIGCONT)
    daemon.wait(lambda s: s["base"]["guard_alive"])  # the daemon and its guard carry on


@pytest.mark.slow
def test_a_killed_daemon_leaves_the_base_stopped(daemon: DaemonProcess, sim: SimulatedKobuki) -> None:
    assert daemon.request("mode", mode="manual")["ok"]
    guard_pid = daemon.status()["base"]["guard_pid"]
    daemon.drive(0.3, 0.0, 0.6)
    t0 = time.monotonic()
    daemon.proc.kill()
    daemon.proc.wait()
    wait_zero_after(sim, t0)
    time.sleep(0.2)
    assert sim.last_base_control() == ZERO
    deadline = time.monotonic() + 5.0
    while Path(f"/proc/{guard_pid}").exists() and Path(f"/proc/{guard_pid}/stat").read_text().split()[2] != "Z":
        assert time.monotonic() < deadline, "the guard outlived its daemon"
        time.sleep(0.05)


@pytest.mark.slow
def test_idle_and_keep_alive_clients_cannot_lock_the_operator_out_of_stop(daemon: DaemonProcess, sim: SimulatedKobuki) -> None:
    import socket
    import subprocess
    import sys

    from qbotd.testing.checkout import REPO

    assert daemon.request("mode", mode="manual")["ok"]
    held = []
    for i in range(20):
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.connect(str(daemon.socket_path))
        if i % 4 == 0:
            s.sendall(b'{"cmd": "ping"}\n')  # a keep-alive client: active, not idle
        held.append(s)
    try:
        time.sleep(0.2)
        proc = subprocess.run(
            [sys.executable, "-m", "qbotd", "mode", "stop", "--socket", str(daemon.socket_path)],
            capture_output=True, text=True, timeout=30, cwd=REPO,
        )
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert daemon.status()["mode"] == "stopped"
    finally:
        for s in held:
            s.close()


@pytest.mark.slow
def test_a_stdout_nobody_reads_does_not_freeze_the_daemon(tmp_path: Path, sim: SimulatedKobuki) -> None:
    """``qbotd run | less`` paused: the pipe fills (64 KiB) and every further write would block.
    The loop must go on — mode changes answered, the base commanded — and count what it dropped."""
    import json
    import socket
    import subprocess
    import sys

    from qbotd.testing.checkout import REPO

    sock_path = tmp_path / "q.sock"
    proc = subprocess.Popen(
        [sys.executable, "-m", "qbotd", "run", "--driver", "qbot2", "--serial", sim.device, "--camera", "none",
         "--socket", str(sock_path), "--robot-id", "qbot9", "--log-level", "debug"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=REPO,
    )

    def request(cmd: str, **fields: object) -> dict[str, object]:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.settimeout(5.0)  # on a frozen loop this times out
            s.connect(str(sock_path))
            s.sendall((json.dumps({"cmd": cmd, **fields}) + "\n").encode())
            data = b""
            while not data.endswith(b"\n"):
                chunk = s.recv(65536)
                assert chunk, "connection closed"
                data += chunk
        reply: dict[str, object] = json.loads(data)
        return reply

    try:
        deadline = time.monotonic() + 30.0
        while True:
            assert proc.poll() is None
            try:
                if request("status")["ok"]:
                    break
            except OSError:
                pass
            assert time.monotonic() < deadline, "daemon never answered"
            time.sleep(0.1)
        # each mode change logs a line (~250 bytes): far more than the pipe holds
        for i in range(1500):
            reply = request("mode", mode="manual" if i % 2 == 0 else "stop")
            assert reply["ok"], reply
        assert request("mode", mode="stop")["ok"]
        t0 = time.monotonic()
        status = request("status")["result"]
        assert isinstance(status, dict)
        assert status["mode"] == "stopped"
        assert status["log"]["dropped"] > 0
        ticks = status["loop"]["ticks"]
        time.sleep(0.3)
        later = request("status")["result"]
        assert isinstance(later, dict) and later["loop"]["ticks"] > ticks  # the control loop runs on
        assert any(c.arrival_s > t0 for c in sim.base_controls())  # and so does the base's stream
    finally:
        proc.kill()
        proc.wait(10)
        assert proc.stdout is not None
        proc.stdout.close()
