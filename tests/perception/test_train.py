"""Training on a tiny seeded subset: reproducible, and the pipeline runs what it makes."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from qbotd.core.camera import CameraMount
from qbotd.core.robot import RgbdFrame
from qbotd.perception.evaluation import image_intrinsics
from qbotd.perception.learning.fit import Recipe, fit, load_folders
from qbotd.perception.learning.samples import REGRESSION_ONLY, build, colour_counts
from qbotd.perception.colortable import ColourTable
from qbotd.perception.modelfile import load_model, save_model
from qbotd.perception.pipeline import VisionPipeline
from qbotd.perception.settings import VisionSettings
from qbotd.testing.checkout import ROBOCUP, needs_data

pytest.importorskip("torch")

TINY = Recipe(epochs=2, jitter=2, top=8, hard_top=8, synthetic_frames=0)


@pytest.fixture(scope="module")
def images() -> list:  # type: ignore[type-arg]
    folders = load_folders([ROBOCUP])
    return [im for f in folders for im in f.images[::8]]


@needs_data
def test_samples_label_balls_and_hard_negatives_from_every_image(images: list) -> None:  # type: ignore[type-arg]
    table = ColourTable.from_counts(*colour_counts(images))
    s = build(images, table, patch_px=24, context=1.5, ds=2, top=8, jitter=2, augment_p=0.5, seed=0)
    assert s.x.shape[1:] == (4, 24, 24) and s.x.dtype == np.float32
    assert s.positives > 0 and (s.y == 0).sum() > s.positives  # every image adds its negatives
    assert set(np.unique(s.y).tolist()) <= {0.0, 1.0, REGRESSION_ONLY}
    assert np.all(s.target[s.y == 0] == 0)  # negatives teach no correction
    again = build(images, table, patch_px=24, context=1.5, ds=2, top=8, jitter=2, augment_p=0.5, seed=0)
    assert np.array_equal(s.x, again.x)  # seeded augmentation


@needs_data
def test_training_is_reproducible_and_the_pipeline_loads_the_result(images: list, tmp_path: Path) -> None:  # type: ignore[type-arg]
    first = fit(images, TINY, threads=1)
    second = fit(images, TINY, threads=1)
    assert first.onnx == second.onnx
    other = fit(images, dataclasses.replace(TINY, seed=1), threads=1)
    assert other.onnx != first.onnx
    path = tmp_path / "tiny.qbm"
    save_model(first, path)
    model = load_model(path)
    assert model.training["images"] == len(images)
    pipe = VisionPipeline(VisionSettings(model_file=str(path)), image_intrinsics(608, 800), CameraMount())
    im = images[0]
    out = pipe.process(RgbdFrame(im.rgb, np.zeros((0, 0), np.uint16), 0.0, 0, pipe.intrinsics))
    assert out.target.detected or out.target.reason
