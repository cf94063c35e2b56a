"""``qbotd plot`` on real recordings: the figures show what was recorded."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from qbotd.telemetry.protowire import decode_pose_in_frame
from qbotd.telemetry.plots import plot_all
from qbotd.telemetry.reading import open_recording

MakeRecording = Callable[..., Any]


def _qbotd(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "qbotd", *argv], capture_output=True, text=True, timeout=60)


def _not_blank(path: Path) -> None:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert img is not None and img.shape[0] > 200 and img.shape[1] > 400
    assert float(img.std()) > 10.0
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 20


@pytest.mark.slow
def test_plot_figures_match_the_recording(make_recording: MakeRecording, tmp_path: Path) -> None:
    path, stats, _ = make_recording(robots=2, duration_s=4.0, rate_hz=20.0, frame_hz=5.0, images=False)
    out = tmp_path / "figs"
    done = _qbotd("plot", str(path), "-o", str(out), "--json")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["robots"] == ["qbot1", "qbot2"] and report["truncated"] is False
    assert set(report["figures"]) == {"paths", "speeds", "modes", "encirclement", "detection"}
    for png in report["figures"].values():
        _not_blank(Path(png))
    figures = json.loads((out / "figures.json").read_text())

    xs: list[float] = []
    ys: list[float] = []
    with open(path, "rb") as f:
        for _, channel, msg in make_reader(f).iter_messages():
            if channel.topic.endswith("/pose"):
                pose = decode_pose_in_frame(msg.data)
                xs.append(pose.x_m)
                ys.append(pose.y_m)
            elif channel.topic == "/world/target":
                target = json.loads(msg.data)
                xs.append(target["x_m"])
                ys.append(target["y_m"])
    (paths_axes,) = figures["paths"]["axes"]
    assert paths_axes["data"] == pytest.approx([min(xs), max(xs), min(ys), max(ys)])
    xlim, ylim = paths_axes["xlim"], paths_axes["ylim"]
    assert xlim[0] <= -2.5 and xlim[1] >= 2.5 and ylim[0] <= -2.5  # the 2.5 m chamber wall is drawn

    radius_axes, spacing_axes = figures["encirclement"]["axes"]
    lo, hi = radius_axes["data"][2:]
    assert -0.05 < lo < 0 < hi < 0.05  # robots are on the 0.8 m circle to ±5 mm noise
    assert radius_axes["data"][:2] == pytest.approx([0.0, (stats.steps - 1) / 20.0])
    assert -5 < spacing_axes["data"][2] < 0 < spacing_axes["data"][3] < 5  # 180° apart
    (det_axes,) = figures["detection"]["axes"]
    assert det_axes["data"][2:] == [1.0, 1.0]  # every synthetic frame had the ball
    (mode_axes,) = figures["modes"]["axes"]
    assert mode_axes["data"][:2] == pytest.approx([0.0, (stats.steps - 1) / 20.0])
    speed_axes = figures["speeds"]["axes"]
    assert len(speed_axes) == 4 and 0.0 <= speed_axes[0]["data"][2] and speed_axes[0]["data"][3] < 1.0


def test_bad_files_give_one_line_and_nonzero_exit(tmp_path: Path) -> None:
    missing = _qbotd("plot", str(tmp_path / "none.mcap"), "-o", str(tmp_path / "o"))
    assert missing.returncode == 1 and missing.stderr.count("\n") == 1 and "No such file" in missing.stderr
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x00" * 100)
    bad = _qbotd("plot", str(junk), "-o", str(tmp_path / "o"))
    assert bad.returncode == 1 and bad.stderr.count("\n") == 1 and "not an MCAP file" in bad.stderr
    assert "Traceback" not in bad.stderr
    assert not (tmp_path / "o").exists()


def test_truncated_recording_still_plots(make_recording: MakeRecording, tmp_path: Path) -> None:
    path, stats, _ = make_recording(robots=1, duration_s=2.0, images=False, chunk_size=4096)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])  # the second half of the chunks and the summary gone
    kept = open_recording(cut)
    assert kept.truncated and 0 < len(kept.on("/qbot1/pose")) < stats.steps
    infos = plot_all(kept, tmp_path / "o")
    (paths_axes,) = next(i for i in infos if i.name == "paths").axes
    xs = [decode_pose_in_frame(m.data).x_m for m in kept.on("/qbot1/pose")]
    assert paths_axes["data"][0] <= min(xs) and paths_axes["data"][1] >= max(xs)
    _not_blank(tmp_path / "o" / "paths.png")
