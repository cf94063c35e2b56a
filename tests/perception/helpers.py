"""Helpers shared by the perception tests: real data paths, frames, a pipeline."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from qbotd.drivers.contracts import RgbdFrame

from qbotd.camera_model import CameraIntrinsics, CameraMount
from qbotd.perception.pipeline import VisionPipeline
from qbotd.perception.settings import VisionSettings

DATA = Path("/work/shared/data")
ROBOCUP = DATA / "robocup-msl"
KINECT = DATA / "kinect-rgbd"
REPO = Path(__file__).resolve().parents[2]
QBOTD = REPO / ".venv" / "bin" / "qbotd"

needs_data = pytest.mark.skipif(not ROBOCUP.is_dir() or not KINECT.is_dir(), reason="shared test data not present")


def make_pipeline(**settings: object) -> VisionPipeline:
    """A pipeline on the Kinect's intrinsics; the hand-rule ``scored`` method unless ``method``
    says otherwise (most tests here are of its rules; test_learned.py tests the learned one)."""
    settings.setdefault("method", "scored")
    return VisionPipeline(VisionSettings(**settings), CameraIntrinsics(), CameraMount())  # type: ignore[arg-type]


def frame(rgb: np.ndarray, depth: np.ndarray | None = None, seq: int = 0) -> RgbdFrame:
    if depth is None:
        depth = np.zeros((0, 0), np.uint16)
    return RgbdFrame(rgb, depth, float(seq), seq, CameraIntrinsics(rgb.shape[1], rgb.shape[0]))
