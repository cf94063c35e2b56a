"""The base guard on its own: a real guard process, a real pipe, the pty Kobuki.

The guard must stop the base when the heartbeat stops (a frozen daemon) and when the pipe closes
(a dead daemon), stay out of the way while heartbeats flow, and come back after a silence.
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from qbotd.codecs import kobuki as p
from qbotd.drivers.qbot2.guard import STOP_PACKET, GuardLink, stop_device
from qbotd.testing.checkout import REPO
from qbotd.worldio.kobuki_pty import SimulatedKobuki

DRIVE = p.velocity_packet(0.3, 0.0, p.FIRMWARE_WHEEL_BASE_M)


@pytest.fixture
def sim() -> Iterator[SimulatedKobuki]:
    s = SimulatedKobuki()
    s.start()
    yield s
    s.stop()


def wait_for(what, timeout_s: float = 10.0) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while not what():
        assert time.monotonic() < deadline, "condition not reached"
        time.sleep(0.01)


def stops_after(sim: SimulatedKobuki, t0: float) -> int:
    return sum(1 for c in sim.base_controls() if c.arrival_s > t0 and c.command == p.BaseControl(0, 0))


def test_the_stop_packet_is_a_zero_base_control() -> None:
    parser = p.PacketParser()
    (payload,) = parser.feed(STOP_PACKET)
    assert p.decode_commands(payload)[0] == [p.BaseControl(0, 0)]


def test_a_silent_heartbeat_stops_the_base_and_a_closed_pipe_too(sim: SimulatedKobuki) -> None:
    device = sim.device
    daemon_fd = os.open(device, os.O_WRONLY | os.O_NOCTTY)
    guard = GuardLink(device, timeout_s=0.1)
    guard.start()
    try:
        # heartbeats with driving commands: the guard never interferes
        t_start = time.monotonic()
        for _ in range(100):
            os.write(daemon_fd, DRIVE)
            guard.beat()
            time.sleep(0.01)
        assert guard.alive
        assert stops_after(sim, t_start) == 0
        assert sim.last_base_control() != p.BaseControl(0, 0)
        # the "daemon" freezes: no beat, no command → the guard writes stops, repeatedly
        t_frozen = time.monotonic()
        wait_for(lambda: stops_after(sim, t_frozen) >= 2)
        assert sim.last_base_control() == p.BaseControl(0, 0)
        # it resumes: the guard is quiet again
        for _ in range(30):
            os.write(daemon_fd, DRIVE)
            guard.beat()
            time.sleep(0.01)
        t_resumed = time.monotonic()
        for _ in range(50):
            os.write(daemon_fd, DRIVE)
            guard.beat()
            time.sleep(0.01)
        assert stops_after(sim, t_resumed) == 0
        # the "daemon" dies: the pipe closes, the guard stops the base and exits
        t_dead = time.monotonic()
        guard.close()
        assert stops_after(sim, t_dead) >= 1
        assert not guard.alive
    finally:
        guard.close()
        os.close(daemon_fd)


def test_a_killed_guard_is_respawned_on_the_next_beat(sim: SimulatedKobuki) -> None:
    guard = GuardLink(sim.device, timeout_s=0.1)
    guard.start()
    try:
        first = guard.pid
        assert first is not None
        os.kill(first, 9)
        wait_for(lambda: not guard.alive)
        wait_for(lambda: (guard.beat(), guard.alive and guard.pid != first)[1])
        assert guard.spawns == 2
    finally:
        guard.close()


def test_stop_device_writes_stops_even_when_nothing_else_runs(sim: SimulatedKobuki) -> None:
    t0 = time.monotonic()
    assert stop_device(sim.device, count=3) == 3
    wait_for(lambda: stops_after(sim, t0) == 3)


def test_the_units_exec_stop_post_stops_the_base(sim: SimulatedKobuki, tmp_path: Path) -> None:
    """The command systemd runs after the service ended, as written in the unit, for real."""
    unit = (REPO / "systemd" / "qbotd@.service").read_text()
    (line,) = [ln for ln in unit.splitlines() if ln.startswith("ExecStopPost=")]
    command = line.removeprefix("ExecStopPost=").lstrip("-")
    config = tmp_path / "qbot3.toml"
    config.write_text(f'[robot]\nid = "qbot3"\ndriver = "qbot2"\n[qbot2]\ndevice = "{sim.device}"\n')
    argv = shlex.split(command.replace("%i", "qbot3").replace("/etc/qbotd/qbot3.toml", str(config)))
    assert argv[0] == "/opt/qbotd/.venv/bin/qbotd"
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "qbotd", *argv[1:]], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    wait_for(lambda: stops_after(sim, t0) >= 3)


def test_guard_stop_without_a_base_is_an_error_not_a_traceback(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "qbotd", "guard", "stop", "--serial", str(tmp_path / "absent")],
        capture_output=True, text=True, timeout=60, cwd=REPO,
    )
    assert proc.returncode == 1 and "no stop written" in proc.stderr and "Traceback" not in proc.stderr
