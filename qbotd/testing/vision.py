"""Vision testing: frames and pipelines from arrays, and a drawn scene with a learned calibration.

:func:`scene` draws 640×480 frames with OpenCV — a green field below a white wall, yellow discs,
seeded noise — so the geometry is exact; :func:`calibration` learns the colour model from five of
them with one ball each (the documented protocol).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from qbotd.core.camera import CameraIntrinsics, CameraMount
from qbotd.core.robot import RgbdFrame
from qbotd.perception.calibration import ColorCalibration, learn_from_labels
from qbotd.perception.pipeline import VisionPipeline
from qbotd.perception.settings import VisionSettings


def make_pipeline(**settings: object) -> VisionPipeline:
    """A pipeline with default optics and the given ``[vision]`` settings — the hand-rule
    ``scored`` method unless ``method`` says otherwise (most perception tests are of its rules;
    tests/perception/test_learned.py tests the default, learned, method)."""
    settings.setdefault("method", "scored")
    return VisionPipeline(VisionSettings(**settings), CameraIntrinsics(), CameraMount())  # type: ignore[arg-type]


def frame(rgb: npt.NDArray[np.uint8], depth: npt.NDArray[np.uint16] | None = None, seq: int = 0) -> RgbdFrame:
    """An RGB-D frame of ``rgb`` (no depth unless given), stamped ``seq`` seconds."""
    if depth is None:
        depth = np.zeros((0, 0), np.uint16)
    return RgbdFrame(rgb, depth, float(seq), seq, CameraIntrinsics(rgb.shape[1], rgb.shape[0]))


FIELD_RGB = (40, 150, 50)
WALL_RGB = (225, 225, 220)
BALL_RGB = (235, 205, 40)
HORIZON_PX = 200


def scene(balls: list[tuple[int, int, int]], seed: int, shade_below_px: int = 0) -> npt.NDArray[np.uint8]:
    """640×480: wall above row ``HORIZON_PX``, field below; yellow discs (u, v, radius); the
    bottom ``shade_below_px`` rows of each disc lost in the field's colour (a rim too dark for
    the colour model, or hidden behind something)."""
    import cv2

    rng = np.random.default_rng(seed)
    img = np.empty((480, 640, 3), np.uint8)
    img[:HORIZON_PX] = WALL_RGB
    img[HORIZON_PX:] = FIELD_RGB
    for u, v, r in balls:
        cv2.circle(img, (u, v), r, BALL_RGB, -1)
        if shade_below_px:
            disc = np.zeros(img.shape[:2], np.uint8)
            cv2.circle(disc, (u, v), r, 1, -1)
            disc[: v + r - shade_below_px + 1] = 0
            img[disc > 0] = FIELD_RGB
    noisy = img.astype(np.int16) + rng.integers(-6, 7, img.shape)
    out: npt.NDArray[np.uint8] = np.clip(noisy, 0, 255).astype(np.uint8)
    return out


def calibration() -> ColorCalibration:
    """Learned from five frames with one ball on the field each (the documented protocol)."""
    samples = []
    for i, (u, v, r) in enumerate([(200, 300, 14), (420, 330, 12), (320, 260, 10), (120, 400, 16), (520, 280, 11)]):
        samples.append((scene([(u, v, r)], seed=i), (float(u), float(v), 2.0 * r + 1, 2.0 * r + 1)))
    return learn_from_labels(samples, source="test")
