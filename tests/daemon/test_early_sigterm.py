"""SIGTERM while ``qbotd run`` is still starting is a clean stop (exit 0), not a kill.

Before, a SIGTERM before the daemon's signal handlers were installed killed the process with the
default action (exit -15: ``qbotd demo`` and systemd saw a killed daemon), and one during
``Daemon.start`` (driver, sockets, mesh) was lost entirely.  The signal is sent at two points
found from outside, not by timing: as soon as the process catches SIGTERM at all (still
importing), and once it logged "qbotd starting" (config loaded, driver and daemon starting).
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from qbotd.testing.checkout import REPO


def _catches_sigterm(pid: int) -> bool:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) & (1 << (signal.SIGTERM - 1)))
    return False


@pytest.mark.parametrize("moment", ["importing", "starting"])
def test_sigterm_during_startup_exits_cleanly(tmp_path: Path, moment: str) -> None:
    log = tmp_path / "run.log"
    with log.open("wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "qbotd", "run", "--driver", "fake", "--socket", str(tmp_path / "q.sock")],
            stdout=out, stderr=subprocess.STDOUT, cwd=REPO,
        )
        ready: Callable[[], bool] = (
            (lambda: _catches_sigterm(proc.pid)) if moment == "importing" else (lambda: "qbotd starting" in log.read_text())
        )
        deadline = time.monotonic() + 30.0
        while not ready():
            assert proc.poll() is None and time.monotonic() < deadline, log.read_text()[-2000:]
            time.sleep(0.002)
        proc.send_signal(signal.SIGTERM)
        try:
            code = proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            raise AssertionError(f"still running 30 s after SIGTERM:\n{log.read_text()[-2000:]}") from None
    assert code == 0, log.read_text()[-2000:]
