"""Every class of bad input is a FrameError with a clear message, never another exception."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from qbotd.core.camera import CameraIntrinsics
from qbotd.core.robot import RgbdFrame
from qbotd.perception.errors import FrameError
from qbotd.perception.frames import depth_to_mm, read_depth_mm, read_rgb
from qbotd.testing.vision import frame, make_pipeline

GOOD = np.zeros((480, 640, 3), np.uint8)


@pytest.mark.parametrize(
    ("rgb", "depth", "message"),
    [
        (np.zeros((480, 640), np.uint8), None, "expected shape H×W×3"),
        (np.zeros((480, 640, 4), np.uint8), None, "expected shape H×W×3"),
        (np.zeros((480, 640, 3), np.float32), None, "expected dtype uint8"),
        (np.zeros((0, 0, 3), np.uint8), None, "empty or too small"),
        ([[1, 2, 3]], None, "expected a numpy array"),
        (GOOD, np.zeros((240, 320), np.uint16), "does not match the RGB image"),
        (GOOD, np.zeros((480, 640), np.float32), "expected dtype uint16"),
        (GOOD, np.zeros((480, 640, 3), np.uint16), "expected shape H×W"),
    ],
)
def test_bad_frames_raise_frame_error(rgb: object, depth: object, message: str) -> None:
    pipe = make_pipeline()
    bad = RgbdFrame(rgb, depth if depth is not None else np.zeros((0, 0), np.uint16), 0.0, 0, CameraIntrinsics())  # type: ignore[arg-type]
    with pytest.raises(FrameError, match=message):
        pipe.process(bad)


def test_frame_error_is_a_value_error() -> None:
    assert issubclass(FrameError, ValueError)


def test_frame_size_not_matching_intrinsics() -> None:
    rgb = np.zeros((100, 120, 3), np.uint8)
    bad = RgbdFrame(rgb, np.zeros((0, 0), np.uint16), 0.0, 0, CameraIntrinsics())
    with pytest.raises(FrameError, match="120×100 px but the camera intrinsics are 640×480"):
        make_pipeline().process(bad)


def test_pipeline_keeps_working_after_bad_frames() -> None:
    pipe = make_pipeline()
    with pytest.raises(FrameError):
        pipe.process(frame(np.zeros((480, 640), np.uint8)))
    assert pipe.process(frame(GOOD)).target.detected is False


def test_unreadable_image_file(tmp_path: Path) -> None:
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"this is not a PNG")
    with pytest.raises(FrameError, match="not a readable image"):
        read_rgb(junk)
    with pytest.raises(FrameError, match="no such file"):
        read_rgb(tmp_path / "missing.png")


def test_depth_file_must_be_16_bit_single_channel(tmp_path: Path) -> None:
    import cv2

    path = tmp_path / "rgb_as_depth.png"
    cv2.imwrite(str(path), np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(FrameError, match="single-channel"):
        read_depth_mm(path, 0.001)
    gray8 = tmp_path / "gray8.png"
    cv2.imwrite(str(gray8), np.zeros((10, 10), np.uint8))
    with pytest.raises(FrameError, match="16-bit"):
        read_depth_mm(gray8, 0.001)


def test_depth_scale_conversion_keeps_holes() -> None:
    raw = np.array([[0, 5000, 7300]], np.uint16)
    assert depth_to_mm(raw, 1 / 5000).tolist() == [[0, 1000, 1460]]
    with pytest.raises(FrameError, match="depth scale"):
        depth_to_mm(raw, 0.0)
