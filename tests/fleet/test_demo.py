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
