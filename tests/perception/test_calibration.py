"""Calibration files, learning from labels, and unlabelled recalibration after a light change."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from qbotd.core.camera import CameraIntrinsics, CameraMount
from qbotd.core.errors import ConfigError
from qbotd.perception.calibration import (
    ColorCalibration,
    Recalibrator,
    learn_from_labels,
    load_calibration,
    save_calibration,
)
from qbotd.perception.settings import VisionSettings
from qbotd.testing.checkout import ROBOCUP, needs_data
from qbotd.testing.vision import frame, make_pipeline
from qbotd.world import synthetic
from qbotd.world.projection import project_world_sphere
from qbotd.world.render import Renderer


def stationary_frames(level: float, count: int) -> tuple[list[object], object]:
    """Frames of one scene from a robot that stands still (only sensor noise differs)."""
    scene = synthetic.target_scene(2.0, 0.25, level, distractors=True)
    renderer = Renderer(CameraIntrinsics(), seed=4)
    frames = [frame(*renderer.render(scene, synthetic.camera()), i) for i in range(count)]
    return frames, project_world_sphere(CameraIntrinsics(), synthetic.camera(), scene.spheres[0])


def test_recalibration_restores_detection_after_the_light_dims() -> None:
    bright, truth = stationary_frames(1.0, 1)
    pipe = make_pipeline()
    assert pipe.process(bright[0]).target.detected  # type: ignore[arg-type]
    dim, _ = stationary_frames(0.15, 6)
    lost = pipe.process(dim[0]).target  # type: ignore[arg-type]
    assert not lost.detected and lost.reason == "no blob of target colour"

    rec = Recalibrator(VisionSettings(method="scored"), CameraIntrinsics(), CameraMount())
    for f in dim[:5]:
        rec.add(f)  # type: ignore[arg-type]
    cal = rec.result()
    assert cal is not None and cal.color_space == "learned" and cal.source == "recalibration"
    pipe.apply_calibration(cal)
    found = pipe.process(dim[5]).target  # type: ignore[arg-type]
    assert found.detected
    assert abs(found.range_m - truth.range_m) / truth.range_m < 0.02  # type: ignore[attr-defined]
    # At 15 % light the ball's lower half is nearly black: the centroid sits on the lit part,
    # still well inside the ball.
    assert math.hypot(found.u_px - truth.u_px, found.v_px - truth.v_px) < 0.6 * truth.radius_px  # type: ignore[attr-defined]


def test_recalibrator_needs_consistent_finds() -> None:
    rec = Recalibrator(VisionSettings(method="scored"), CameraIntrinsics(), CameraMount())
    empty = frame(np.full((480, 640, 3), 90, np.uint8), np.full((480, 640), 2000, np.uint16))
    for _ in range(4):
        rec.add(empty)
    assert rec.frames == 4 and rec.result() is None
    rec.reset()
    assert rec.frames == 0


def test_save_and_load_round_trip(tmp_path: Path) -> None:
    frames, truth = stationary_frames(1.0, 3)
    box = (truth.u_px, truth.v_px, 2 * truth.radius_px, 2 * truth.radius_px)  # type: ignore[attr-defined]
    cal = learn_from_labels([(f.rgb, box) for f in frames])  # type: ignore[attr-defined]
    path = tmp_path / "cal.toml"
    save_calibration(cal, path)
    assert load_calibration(path) == cal
    assert "lut = " in path.read_text() and not (tmp_path / "cal.toml.tmp").exists()
    # A pipeline configured with the file uses it.
    pipe = make_pipeline(calibration_file=str(path))
    assert pipe.calibration == cal
    t = pipe.process(frames[0]).target  # type: ignore[arg-type]
    assert t.detected and math.hypot(t.u_px - truth.u_px, t.v_px - truth.v_px) < 1.0  # type: ignore[attr-defined]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('color_space = "lab"\n', "color_space: Invalid enum value 'lab'"),
        ("hsv_lower = [20, 100]\n", "hsv_lower: expected a array of length 3"),
        ("bogus = 1\n", "bogus: unknown key"),
        ('color_space = "learned"\nlut = "not base64!"\n', "lut: expected base64 zlib data of 4096 scores"),
        ("version = [\n", "invalid TOML"),
    ],
)
def test_bad_calibration_files(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message) as info:
        load_calibration(path)
    assert str(info.value).startswith(str(path))


def test_missing_calibration_file_named(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="file not found"):
        load_calibration(tmp_path / "none.toml")


def test_learning_needs_a_target_box() -> None:
    with pytest.raises(ValueError, match="no labelled target pixels"):
        learn_from_labels([(np.zeros((50, 50, 3), np.uint8), None)])


def test_settings_thresholds_are_the_default_calibration() -> None:
    s = VisionSettings(hsv_lower=(10, 50, 50))
    assert ColorCalibration.from_settings(s).hsv_lower == (10, 50, 50)


@needs_data
def test_learned_thresholds_are_readable_hsv() -> None:
    from qbotd.perception.evaluation import read_labels, split_calibration
    from qbotd.perception.frames import read_rgb

    calib, _ = split_calibration(read_labels(ROBOCUP / "ball_boxes_pixels.csv"), 5)
    chosen = calib["20230709/r5"]
    cal = learn_from_labels([(read_rgb(ROBOCUP / lab.image), lab.box) for lab in chosen])
    # A yellow ball: the learned box sits around OpenCV hue 20–35.
    assert 15 <= cal.hsv_lower[0] <= 30 and 28 <= cal.hsv_upper[0] <= 45
    assert cal.target_pixels > 500


def test_threshold_choice_most_hits_then_margin_up_to_its_noise_then_the_plateaus_centre() -> None:
    from qbotd.perception.calibration import SELECTION_GRID, choose_threshold

    def folds(hits: int, *margins: float) -> list[tuple[int, float]]:
        """Five folds: the first ``hits`` hit, the others miss; the given fold margins."""
        return [(1 if i < hits else 0, m) for i, m in enumerate(margins)]

    low = {g: folds(0, -1, -1, -1, -1, -1) for g in SELECTION_GRID}
    # Hits first, whatever the margin or the strictness.
    assert choose_threshold({**low, (4, 120.0, 0.0): folds(3, 1, 1, 1, 1, 1), (4, 15.0, 1.0): folds(4, 0, 0, 0, 0, 0)}) == (4, 15.0, 1.0)
    # A margin ahead in every fold (mean difference 0.1, no spread) is more than noise.
    ahead = {**low, (4, 15.0, 0.0): folds(5, 0.6, 0.6, 0.6, 0.6, 0.6), (4, 30.0, 1.0): folds(5, 0.5, 0.5, 0.5, 0.5, 0.5)}
    assert choose_threshold(ahead) == (4, 15.0, 0.0)
    # A lead of one fold only (mean 0.1, standard error 0.1) is noise: a plateau of two, and of
    # two the stricter — 30 with its weak level at 15 accepts less than plain 15.
    one_fold = {**low, (4, 15.0, 0.0): folds(5, 1.0, 0.5, 0.5, 0.5, 0.5), (4, 30.0, 1.0): folds(5, 0.5, 0.5, 0.5, 0.5, 0.5)}
    assert choose_threshold(one_fold) == (4, 30.0, 1.0)
    # An exact tie the same, whichever comes first in the grid or the mapping.
    tie = {**low, (4, 15.0, 0.0): folds(5, 0.5, 0.6, 0.5, 0.5, 0.5), (4, 30.0, 1.0): folds(5, 0.5, 0.6, 0.5, 0.5, 0.5)}
    assert choose_threshold(tie) == (4, 30.0, 1.0)
    assert choose_threshold(dict(reversed(tie.items()))) == (4, 30.0, 1.0)
    # A weak level is looser than the plain ratio: plain 60 over 60 with a weak level.
    assert choose_threshold({**low, (5, 60.0, 1.0): folds(2, 0, 0, 0, 0, 0), (5, 60.0, 0.0): folds(2, 0, 0, 0, 0, 0)}) == (5, 60.0, 0.0)
    # The plateau stays in the best option's table size: 32 levels tied with it do not count.
    other_size = {**low, (4, 30.0, 0.0): folds(1, 0, 0, 0, 0, 0), (5, 60.0, 0.0): folds(1, 0, 0, 0, 0, 0)}
    assert choose_threshold(other_size) == (4, 30.0, 0.0)
    # A wider plateau: its centre in the chain loosest → strictest (15 weak, 15, 30 weak, …, 120),
    # of two middle options the stricter; a clean synthetic scene ties all eight.
    three = {**low, **{g: folds(4, 1, 1, 1, 1, 0) for g in ((4, 15.0, 0.0), (4, 30.0, 1.0), (4, 30.0, 0.0))}}
    assert choose_threshold(three) == (4, 30.0, 1.0)
    eight = {**low, **{g: folds(5, 0.7, 0.7, 0.7, 0.6, 0.7) for g in SELECTION_GRID if g[0] == 4}}
    assert choose_threshold(eight) == (4, 60.0, 1.0)
    # The table size by the one-standard-error rule too, towards the coarser table (32 levels
    # against the best 16-level option with as many hits; the plateau is then taken among its
    # options): a lead of one fold only is noise, a lead in every fold is not, and hits come first.
    half = (0.5,) * 5
    for finer, coarser, expected in (
        (folds(5, 1.0, 0.5, 0.5, 0.5, 0.5), folds(5, *half), (4, 60.0, 0.0)),
        (folds(5, 0.6, 0.6, 0.6, 0.6, 0.6), folds(5, *half), (5, 120.0, 0.0)),
        (folds(5, *half), folds(4, 0.9, 0.9, 0.9, 0.9, 0.9), (5, 120.0, 0.0)),
    ):
        assert choose_threshold({**low, (5, 120.0, 0.0): finer, (4, 60.0, 0.0): coarser}) == expected
