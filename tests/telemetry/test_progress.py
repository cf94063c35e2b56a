"""The progress bar draws on a real terminal and stays silent in --json mode or a pipe."""

from __future__ import annotations

import fcntl
import io
import os
import select
import struct
import termios

from qbotd.telemetry.progress import progress


def _read_all(fd: int) -> bytes:
    out = b""
    while select.select([fd], [], [], 0.2)[0]:
        chunk = os.read(fd, 65536)
        if not chunk:
            break
        out += chunk
    return out


def test_draws_on_a_tty_and_not_in_json_mode() -> None:
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # a terminal has a size
    try:
        with os.fdopen(slave, "w", closefd=False) as tty:
            with progress(50, "sim", stream=tty, unit="step") as bar:
                assert bar.enabled
                for _ in range(50):
                    bar.update(1)
            tty.flush()
            drawn = _read_all(master).decode(errors="replace")
            assert "sim:" in drawn and "/50 [" in drawn  # the bar (cleared again on close)
            with progress(50, "sim", stream=tty, json_mode=True) as quiet:
                quiet.update(50)
            tty.flush()
            assert not quiet.enabled and quiet.count == 50
            assert _read_all(master) == b""
    finally:
        os.close(master)
        os.close(slave)


def test_silent_when_not_a_tty() -> None:
    pipe = io.StringIO()
    with progress(10, "sim", stream=pipe) as bar:
        bar.update(10)
        bar.set_postfix(sim_s=1.0)
    assert not bar.enabled and bar.count == 10 and pipe.getvalue() == ""
