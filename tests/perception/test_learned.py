"""The learned detector: the shipped model file, its checks, and what it finds in real images."""

from __future__ import annotations

import hashlib
import json
import re
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from qbotd.core.camera import CameraMount
from qbotd.core.robot import RgbdFrame
from qbotd.perception.evaluation import group_by_image, image_intrinsics, in_box, read_labels
from qbotd.perception.frames import read_depth_mm, read_rgb
from qbotd.perception.learning.crossval import assign_folds
from qbotd.perception.learning.fit import Folder
from qbotd.perception.modelfile import MAGIC, ModelFileError, load_model, shipped_model_path
from qbotd.perception.pipeline import VisionPipeline
from qbotd.perception.settings import VisionSettings
from qbotd.testing.checkout import KINECT, QBOTD, REPO, ROBOCUP, needs_data

VENUES = ROBOCUP.parent / "robocup-venues"
LEARNED = VisionSettings(method="learned")


def test_the_shipped_model_is_small_and_its_card_names_its_checksum() -> None:
    path = shipped_model_path()
    assert path.is_file() and path.stat().st_size <= 2 * 1024 * 1024
    model = load_model()
    assert model.patch_px > 0 and 0.0 < model.threshold < 1.0
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    assert model.sha256 == digest
    assert digest in (REPO / "docs" / "model-card.md").read_text(encoding="utf-8")


def _broken(tmp_path: Path, blob: bytes) -> Path:
    path = tmp_path / "model.qbm"
    path.write_bytes(blob)
    return path


def _with_header(blob: bytes, **changes: object) -> bytes:
    (size,) = struct.unpack_from("<I", blob, len(MAGIC))
    start = len(MAGIC) + 4
    header = json.loads(blob[start : start + size])
    header.update(changes)
    raw = json.dumps(header).encode()
    return MAGIC + struct.pack("<I", len(raw)) + raw + blob[start + size :]


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda b: b[: len(b) // 2], "truncated"),
        (lambda b: b[:10], "truncated"),
        (lambda b: b"PK\x03\x04" + b[4:], "not a qbotd detector model file"),
        (lambda b: _with_header(b, format_version=99), "format version 99"),
        (lambda b: b[:-5] + bytes(5), "corrupted"),
        (lambda b: b + b"extra", "after its payload"),
    ],
)
def test_a_damaged_model_file_is_refused_with_one_line_naming_it(tmp_path: Path, damage: object, message: str) -> None:
    path = _broken(tmp_path, damage(shipped_model_path().read_bytes()))  # type: ignore[operator]
    with pytest.raises(ModelFileError) as err:
        VisionPipeline(VisionSettings(method="learned", model_file=str(path)), image_intrinsics(640, 480), CameraMount())
    text = str(err.value)
    assert "\n" not in text and text.startswith(str(path)) and message in text


def test_a_missing_model_file_fails_config_check(tmp_path: Path) -> None:
    missing = tmp_path / "none.qbm"
    r = subprocess.run(
        [str(QBOTD), "config", "check", "--set", "vision.method=learned", "--set", f"vision.model_file={missing}"],
        check=False, capture_output=True, text=True, timeout=60,
    )
    assert r.returncode != 0 and r.stdout == ""
    assert re.fullmatch(rf".*{re.escape(str(missing))}: detector model file not found\n", r.stderr)
    ok = subprocess.run([str(QBOTD), "config", "check", "--set", "vision.method=learned"], check=False, capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0 and ok.stdout.startswith("config OK")


def test_folds_never_split_a_date() -> None:
    from qbotd.perception.learning.samples import LabelledImage

    def folder(name: str, n: int) -> Folder:
        return Folder(Path("a"), name, tuple(LabelledImage(np.zeros((1, 1, 3), np.uint8), (), name.split("/")[0]) for _ in range(n)))

    folders = [folder("20190606/r2", 40), folder("20190606/r4", 30), folder("20230709/r5", 70), folder("20240222/r1", 20), folder("20250101/r3", 10), folder("20250102/r1", 10)]
    folds = assign_folds(folders, 4)
    assert sorted(d for f in folds for d in f) == sorted({f.group for f in folders})  # each date in one fold
    assert all(folds) and ["20190606"] in folds  # its two folders stay together
    with pytest.raises(ValueError, match="between 2 and the number of dates"):
        assign_folds(folders, 6)


@needs_data
def test_the_shipped_model_finds_real_balls_without_calibration() -> None:
    labels = [im for im in group_by_image(read_labels(ROBOCUP / "ball_boxes_pixels.csv")) if im.boxes]
    chosen = labels[::12]
    pipe = VisionPipeline(LEARNED, image_intrinsics(608, 800), CameraMount())
    hits = 0
    for seq, im in enumerate(chosen):
        t = pipe.process(RgbdFrame(read_rgb(ROBOCUP / im.image), np.zeros((0, 0), np.uint16), float(seq), seq, pipe.intrinsics)).target
        hits += t.detected and any(in_box(t.u_px, t.v_px, b) for b in im.boxes)
    assert hits >= 0.8 * len(chosen), f"{hits} of {len(chosen)}"


@needs_data
def test_the_kinect_office_frame_has_no_ball() -> None:
    rgb = read_rgb(KINECT / "TUM_color.png")
    depth = read_depth_mm(KINECT / "TUM_depth.png", 0.0002)
    pipe = VisionPipeline(LEARNED, image_intrinsics(640, 480), CameraMount())
    t = pipe.process(RgbdFrame(rgb, depth, 0.0, 0, pipe.intrinsics)).target
    assert not t.detected and t.reason


def test_frames_of_the_wrong_shape_get_a_clear_error() -> None:
    from qbotd.perception.errors import FrameError

    pipe = VisionPipeline(LEARNED, image_intrinsics(640, 480), CameraMount())
    for bad, what in ((np.zeros((480, 640), np.uint8), "H×W×3"), (np.zeros((480, 640, 3), np.float32), "uint8"), (np.zeros((240, 320, 3), np.uint8), "intrinsics")):
        with pytest.raises(FrameError, match=what):
            pipe.process(RgbdFrame(bad, np.zeros((0, 0), np.uint16), 0.0, 0, pipe.intrinsics))


def test_synthetic_frames_it_never_trained_on_are_found_with_their_range() -> None:
    """The issue's synthetic targets for the daemon's path (RGB-D, 0.5–4 m, three light levels,
    distractors): detection ≥ 0.99 within 3 px, median range error ≤ 2 % (training used seed 1000 on)."""
    import math

    from qbotd.core.camera import CameraIntrinsics
    from qbotd.world import synthetic

    intr = CameraIntrinsics()
    pipe = VisionPipeline(LEARNED, intr, CameraMount())
    hits, errors = 0, []
    frames = list(synthetic.frames(intr, 45, seed=3))
    for i, f in enumerate(frames):
        t = pipe.process(RgbdFrame(f.rgb, f.depth_mm, float(i), i, intr)).target
        if t.detected and math.hypot(t.u_px - f.visible_u_px, t.v_px - f.visible_v_px) < 3:
            hits += 1
            if math.isfinite(t.range_m) and f.truth.projection is not None:
                errors.append(abs(t.range_m - f.truth.projection.range_m) / f.truth.projection.range_m)
    assert hits / len(frames) >= 0.99
    assert len(errors) >= 0.8 * hits and float(np.median(errors)) <= 0.02
