"""A full recording disk never crashes the daemon nor loses the MCAP footer silently.

Before: the writer thread died with a traceback and the file had no footer (the standard
``mcap`` reader rejected it); status showed nothing.  On a real, small tmpfs (root only).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from qbotd.testing.checkout import REPO


@pytest.fixture(params=["1m"])
def small_disk(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[Path]:
    mnt = tmp_path / "disk"
    mnt.mkdir()
    size = getattr(request, "param", "1m")
    if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def _read_all(path: Path) -> int:
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        reader = make_reader(fh)
        assert reader.get_summary() is not None
        return sum(1 for _ in reader.iter_messages())


def test_the_recorder_stops_with_a_valid_file_when_the_disk_fills(small_disk: Path) -> None:
    from qbotd.telemetry.bridge import ImageSettings
    from qbotd.telemetry.mcap_recorder import McapRecorder

    path = small_disk / "run.mcap"
    rec = McapRecorder(path, images=ImageSettings(rate_hz=30.0, format="png"), flush_interval_s=0.05, chunk_size=64 * 1024)
    rng = np.random.default_rng(0)
    for i in range(400):  # incompressible images: far more than 1 MiB
        rec.record("/qbot1/pose", i * 0.033, {"x_m": float(i), "y_m": 0.0, "theta_rad": 0.0})
        rec.record_image("/qbot1/image", i * 0.033, rng.integers(0, 255, (120, 160, 3), dtype=np.uint8))
        time.sleep(0.005)
    stats = rec.stats()
    assert stats.disk_full and not stats.summary_missing
    rec.close()
    assert rec._thread is not None and not rec._thread.is_alive()
    assert _read_all(path) > 10
    assert sorted(p.name for p in small_disk.iterdir()) == ["run.mcap"]  # the reserve is gone


@pytest.mark.slow
@pytest.mark.parametrize("small_disk", ["4m"], indirect=True)  # room for the default 1 MiB chunk + reserve
def test_the_daemon_keeps_running_and_reports_a_full_recording_disk(small_disk: Path, tmp_path: Path) -> None:
    sock = tmp_path / "q.sock"
    log = (tmp_path / "daemon.log").open("wb")
    proc = subprocess.Popen(
        [sys.executable, "-m", "qbotd", "run", "--driver", "fake", "--socket", str(sock),
         "--record", str(small_disk / "run.mcap"), "--record-image-hz", "30", "--record-image-format", "png"],
        stdout=log, stderr=subprocess.STDOUT, cwd=REPO,
    )

    def status() -> dict[str, Any] | None:
        try:
            with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
                s.settimeout(5.0)
                s.connect(str(sock))
                s.sendall(b'{"cmd": "status"}\n')
                data = b""
                while not data.endswith(b"\n"):
                    chunk = s.recv(65536)
                    if not chunk:
                        return None
                    data += chunk
            result: dict[str, Any] = json.loads(data)["result"]
            return result
        except OSError:
            return None

    try:
        deadline = time.monotonic() + 60.0
        rows: list[dict[str, Any]] = []
        while not (rows and rows[0]["disk_full"]):
            assert proc.poll() is None, (tmp_path / "daemon.log").read_text()[-3000:]
            assert time.monotonic() < deadline, f"the disk never filled: {rows}"
            st = status()
            rows = st["telemetry"] if st else []
            time.sleep(0.2)
        assert not rows[0]["summary_missing"] and "disk full" in rows[0]["last_error"]
        time.sleep(0.5)
        st = status()
        assert st is not None and st["loop"]["ticks"] > 0 and proc.poll() is None
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(20)
        log.close()
    assert proc.returncode == 0
    assert "Traceback" not in (tmp_path / "daemon.log").read_text()
    assert _read_all(small_disk / "run.mcap") > 0
    assert not os.path.exists(small_disk / ".run.mcap.reserve")
