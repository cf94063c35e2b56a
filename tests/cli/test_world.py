"""``qbotd world record``: the fake world's Kinect view written as a fakenect recording."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from qbotd.testing.cli import run_qbotd
from qbotd.worldio.fakenect import read_recording


def test_record_writes_a_readable_recording_of_the_robots_view(tmp_path: Path) -> None:
    out = tmp_path / "rec"
    result = run_qbotd(["world", "record", "--scenario", "demo", "--robot", "qbot1", "--out", str(out), "--frames", "4"])
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    assert info["frames"] == 4 and info["robot"] == "qbot1"
    frames = list(read_recording(out))
    assert len(frames) == 4
    rgb, depth = frames[0]
    yellow = (rgb[..., 0] >= 150) & (rgb[..., 1] >= 120) & (rgb[..., 2] <= 90)
    assert yellow.sum() > 100  # the ball, straight ahead of qbot1
    assert 1500 < float(np.median(depth[yellow & (depth > 0)])) < 2300
    again = run_qbotd(["world", "record", "--out", str(out), "--frames", "1"])
    assert again.returncode == 1 and "use --overwrite" in again.stderr
    assert len(again.stderr.strip().splitlines()) == 1


def test_record_unknown_robot_is_one_line(tmp_path: Path) -> None:
    result = run_qbotd(["world", "record", "--robot", "qbot9", "--out", str(tmp_path / "x")])
    assert result.returncode == 1
    assert "robot 'qbot9' is not in scenario demo" in result.stderr
    assert "Traceback" not in result.stderr


def test_a_bind_port_past_65535_is_a_usage_error() -> None:
    # libzmq wrapped it: --bind tcp://127.0.0.1:99999 served on 34463 and said so nowhere.
    result = run_qbotd(["world", "--bind", "tcp://127.0.0.1:99999", "--duration", "1"])
    assert result.returncode == 2, result.stderr
    assert "port 99999 is outside 0–65535" in result.stderr and len(result.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "args",
    [
        ["world", "--bind", "tcp://127.0.0.1:0", "--duration", "0.5", "--seed", "-3"],
        ["sim", "encircle", "--fast", "--duration", "1", "--seed", "-5"],
        ["pursuit", "--runs", "1", "--seed", "-1"],
    ],
    ids=["world", "sim", "pursuit"],
)
def test_a_negative_seed_is_a_usage_error_not_a_numpy_traceback(args: list[str]) -> None:
    result = run_qbotd(args)
    assert result.returncode == 2, result.stderr
    assert "argument --seed: expected an integer >= 0" in result.stderr
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1
