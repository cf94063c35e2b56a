"""``qbotd demo`` as a user runs it: progress, then SIGTERM (as Ctrl-C) stops every process it
started and still writes the summary."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow


def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-eo", "pid,ppid"], capture_output=True, text=True).stdout.split("\n")[1:]
    return [int(p) for p, pp in (line.split() for line in out if line.strip()) if int(pp) == pid]


def test_demo_stops_everything_on_sigterm(tmp_path: Path) -> None:
    out_dir = tmp_path / "demo"
    proc = subprocess.Popen(
        [sys.executable, "-m", "qbotd", "demo", "--out", str(out_dir), "--duration", "120", "--no-record"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        assert proc.stderr is not None
        deadline = time.monotonic() + 60
        progress = 0
        while time.monotonic() < deadline and progress < 2:
            line = proc.stderr.readline()
            progress += line.lstrip().startswith("t=")
        assert progress >= 2, "no progress lines"
        children = _children(proc.pid)
        assert len(children) == 4  # world + three daemons
        proc.send_signal(signal.SIGTERM)
        stdout, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130
    assert "demo summary" in stdout
    for pid in children:
        assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(f"/proc/{pid}/status").read_text().lower()
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["interrupted"] is True
    assert summary["exit_codes"] == {"qbot1": 0, "qbot2": 0, "qbot3": 0, "world": 0}
    assert (out_dir / "truth.csv").read_text().count("\n") > 5
    import cv2

    paths = cv2.imread(str(out_dir / "paths.png"))
    assert paths is not None and paths.shape[0] > 300
    assert len({tuple(px) for px in paths.reshape(-1, 3)[::97]}) > 20  # lines in several colours, not blank


def test_a_second_demo_replaces_the_first_ones_recordings(tmp_path: Path) -> None:
    """``make demo`` twice: the recorder refuses to overwrite a recording, so the demo clears
    the recordings it made before (the robots' own files only) instead of stopping at once."""
    out_dir = tmp_path / "demo"
    recordings = out_dir / "recordings"
    recordings.mkdir(parents=True)
    (recordings / "qbot1.mcap").write_bytes(b"an earlier demo")
    (recordings / "qbot2-001.mcap").write_bytes(b"an earlier demo, second part")
    (recordings / "notes.txt").write_text("not the demo's")
    proc = subprocess.run(
        [sys.executable, "-m", "qbotd", "demo", "--out", str(out_dir), "--duration", "4", "--settle", "1"],
        capture_output=True, text=True, timeout=240,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "replacing 2 recording file(s)" in proc.stderr
    for rid in ("qbot1", "qbot2", "qbot3"):
        assert (recordings / f"{rid}.mcap").read_bytes()[:5] == b"\x89MCAP"
    assert not (recordings / "qbot2-001.mcap").exists()
    assert (recordings / "notes.txt").read_text() == "not the demo's"
