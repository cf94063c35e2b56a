"""A recording process killed with SIGKILL leaves a file the independent reader can read."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

from qbotd.telemetry.protowire import decode_pose_in_frame
from qbotd.telemetry.reading import open_recording

SCRIPT = Path(__file__).with_name("record_until_killed.py")


@pytest.mark.timeout(60)
def test_sigkill_leaves_a_readable_prefix(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, str(SCRIPT), str(path)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    try:
        for line in proc.stdout:
            if line.strip() == "step 100":  # ≥ 1 s of recording: several 0.2 s flushes
                break
        else:
            pytest.fail(f"recorder exited early with {proc.wait()}")
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        assert proc.wait(timeout=10) == -signal.SIGKILL
    with open(path, "rb") as f:  # no summary: the indexed reader cannot use the file
        with pytest.raises(Exception):
            summary = make_reader(f).get_summary()
            assert summary is not None
    recording = open_recording(path)
    assert recording.truncated
    poses = recording.on("/qbot1/pose")
    assert len(poses) >= 50  # all but the last ≤ 0.2 s (one flush interval) survived
    xs = [decode_pose_in_frame(m.data).x_m for m in poses]
    assert xs == pytest.approx([k * 0.001 for k in range(len(xs))])  # a gap-free prefix
    assert [m.log_time_ns for m in poses] == [round(k * 0.01 * 1e9) for k in range(len(poses))]
    assert len(recording.json_on("/qbot1/mode")) >= 50
    assert recording.on("/qbot1/image")


def test_forgotten_close_still_finishes_the_file_at_exit(tmp_path: Path) -> None:
    path = tmp_path / "forgot.mcap"
    code = (
        "import sys; from pathlib import Path; from qbotd.telemetry.mcap_recorder import McapRecorder\n"
        "rec = McapRecorder(Path(sys.argv[1]))\n"
        "for i in range(100): rec.record('/qbot1/mode', i * 0.1, {'mode': str(i)})\n"
    )
    subprocess.run([sys.executable, "-c", code, str(path)], check=True, timeout=60)
    recording = open_recording(path)
    assert not recording.truncated and recording.message_counts["/qbot1/mode"] == 100
