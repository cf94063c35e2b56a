"""sd_notify against real AF_UNIX datagram sockets (a path and the abstract namespace)."""

from __future__ import annotations

import os
import socket
import uuid
from pathlib import Path

import pytest

from qbotd.daemon.notify import Notifier


def receiver(address: str) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind("\0" + address[1:] if address.startswith("@") else address)
    sock.settimeout(2.0)
    return sock


@pytest.mark.parametrize("abstract", [False, True], ids=["path", "abstract"])
def test_messages_arrive_as_datagrams(tmp_path: Path, abstract: bool) -> None:
    address = f"@qbotd-test-{uuid.uuid4().hex[:8]}" if abstract else str(tmp_path / "notify")
    sock = receiver(address)
    notifier = Notifier.from_env({"NOTIFY_SOCKET": address})
    try:
        assert notifier.enabled
        assert notifier.ready("qbot1: detection")
        assert sock.recv(4096).decode().splitlines() == ["READY=1", "STATUS=qbot1: detection", f"MAINPID={os.getpid()}"]
        assert notifier.status("qbot1: follow (event: target seen)")
        assert sock.recv(4096) == b"STATUS=qbot1: follow (event: target seen)"
        assert notifier.stopping()
        assert sock.recv(4096) == b"STOPPING=1\nSTATUS=stopping"
    finally:
        notifier.close()
        sock.close()


def test_a_newline_in_a_status_cannot_add_an_assignment(tmp_path: Path) -> None:
    # Mode causes quote outside text (``mesh: <sender>``); each line of a datagram is an
    # assignment to systemd, so "x\nSTOPPING=1" would tell it the service is stopping.
    address = str(tmp_path / "notify")
    sock = receiver(address)
    notifier = Notifier.from_env({"NOTIFY_SOCKET": address})
    try:
        assert notifier.status("qbot1: stopped (mesh: x\nSTOPPING=1\nWATCHDOG=trigger)")
        assert sock.recv(4096).decode().splitlines() == ["STATUS=qbot1: stopped (mesh: x STOPPING=1 WATCHDOG=trigger)"]
    finally:
        notifier.close()
        sock.close()


def test_watchdog_pings_at_half_the_interval(tmp_path: Path) -> None:
    address = str(tmp_path / "notify")
    sock = receiver(address)
    notifier = Notifier.from_env({"NOTIFY_SOCKET": address, "WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(os.getpid())})
    assert notifier.watchdog_interval_s == 1.0
    sent = [notifier.watchdog(t) for t in (0.0, 0.5, 0.99, 1.0, 1.5, 2.1)]
    assert sent == [True, False, False, True, False, True]
    assert [sock.recv(64) for _ in range(3)] == [b"WATCHDOG=1"] * 3
    notifier.close()
    sock.close()


def test_watchdog_for_another_pid_or_without_socket_is_off() -> None:
    assert Notifier.from_env({"NOTIFY_SOCKET": "/x", "WATCHDOG_USEC": "1000", "WATCHDOG_PID": "1"}).watchdog_interval_s is None
    quiet = Notifier.from_env({})
    assert not quiet.enabled and quiet.ready("x") is False and quiet.watchdog(0.0) is False


def test_a_vanished_manager_never_raises(tmp_path: Path) -> None:
    notifier = Notifier.from_env({"NOTIFY_SOCKET": str(tmp_path / "gone")})
    assert notifier.send(READY=1) is False
    assert notifier.failed == 1
    assert Notifier.from_env({"NOTIFY_SOCKET": "relative/path"}).enabled is False
