"""``qbotd replay``: the real vision pipeline re-run on recorded frames."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from qbotd.config import load_robot_config
from qbotd.perception.calibration import ColorCalibration, save_calibration
from qbotd.perception.pipeline import VisionPipeline
from qbotd.telemetry.bridge import ImageSettings, wait_idle
from qbotd.telemetry.mcap_recorder import McapRecorder
from qbotd.telemetry.workload import FleetWorkload
from qbotd.testing.checkout import REPO

CONFIG = REPO / "config" / "robot.toml"


def _record(path: Path, image_format: str) -> int:
    """A run whose target observations came from the real pipeline, every frame recorded."""
    cfg = load_robot_config(CONFIG)
    pipeline = VisionPipeline(cfg.vision, cfg.camera.intrinsics(), cfg.camera.mount())
    rec = McapRecorder(path, images=ImageSettings(rate_hz=5.0, format=image_format))  # type: ignore[arg-type]
    stats = FleetWorkload(1, seed=3, intrinsics=cfg.camera.intrinsics()).run(
        rec, 1.6, rate_hz=10.0, frame_hz=5.0, perceive=lambda f: pipeline.process(f).target,
        on_step=lambda _t: wait_idle(rec),  # pace like a real-time producer: no frame replaced
    )
    rec.close()
    assert rec.stats().dropped_images == 0
    assert stats.detections == stats.frames == 8
    return stats.frames


def _replay(*argv: str) -> dict[str, Any]:
    done = subprocess.run(
        [sys.executable, "-m", "qbotd", "replay", *argv, "--config", str(CONFIG), "--json"],
        capture_output=True, text=True, timeout=60,
    )
    assert done.returncode == 0, done.stderr
    result: dict[str, Any] = json.loads(done.stdout)
    return result


@pytest.mark.slow
def test_same_calibration_no_difference_wrong_one_loses_everything(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    frames = _record(path, "png")
    same = _replay(str(path))
    assert same["frames"] == same["compared"] == frames
    assert (same["same"], same["shifted"], same["added"], same["lost"], same["errors"]) == (frames, 0, 0, 0, 0)
    assert same["differs"] is False and same["max_shift_px"] == 0.0 and same["missing_depth"] == 0

    blue = tmp_path / "blue.toml"
    save_calibration(ColorCalibration(hsv_lower=(100, 100, 80), hsv_upper=(130, 255, 255), source="test"), blue)
    wrong = _replay(str(path), "--calibration", str(blue))
    assert wrong["calibration"] == str(blue)
    assert wrong["lost"] == frames and wrong["same"] == 0 and wrong["differs"] is True
    assert all(d["kind"] == "lost" and d["detail"] for d in wrong["diffs"])


@pytest.mark.slow
def test_jpeg_frames_replay_within_a_pixel(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    frames = _record(path, "jpeg")
    result = _replay(str(path))
    assert result["image_formats"] == ["jpeg"]
    assert result["lost"] == result["added"] == 0 and result["compared"] == frames
    assert 0.0 < result["max_shift_px"] < 1.0  # compression moves the centroid, a little


def test_recording_without_frames_is_a_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "noframes.mcap"
    rec = McapRecorder(path)
    rec.record("/qbot1/pose", 0.0, {"x_m": 0.0, "y_m": 0.0, "theta_rad": 0.0})
    rec.close()
    done = subprocess.run([sys.executable, "-m", "qbotd", "replay", str(path), "--config", str(CONFIG)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 1 and "no camera frames" in done.stderr and done.stderr.count("\n") == 1
