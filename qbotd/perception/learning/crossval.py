"""Grouped cross-validation of the learned detector (``qbotd vision crossval``).

Protocol:

* The folders of every data set given are pooled and split into ``k`` folds by *date* (the
  folder path's first component): a date is never in both a fold's training and its test data.
  Dates are dealt to folds largest first, each to the fold with the fewest images so far, so
  folds are about the same size (deterministic: ties by date).
* Per fold, a model is trained (``fit.fit``, the shipped model's :class:`~fit.Recipe`) on the
  other folds' images plus the synthetic frames handed in, and only on those.
* Each test folder is then scored twice on the same images, each image once
  (``evaluation.Tally``): *calibrated* — its own first ``calibrate`` images with a ball (sorted
  by path) calibrate the pipeline as ``qbotd vision calibrate`` would and are left out of the
  scoring — and *uncalibrated* — no calibration.  Both run the daemon's ``VisionPipeline`` with
  the fold's model (no depth: the RoboCup images have none).

The result: ``calibrated`` and ``uncalibrated`` (pooled metrics), ``datasets`` (per data set, each
both ways), ``folders`` (per folder), ``folds`` (dates and training size per fold).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict
from typing import Any

import msgspec
import numpy as np

from qbotd.core.camera import CameraMount
from qbotd.core.robot import RgbdFrame
from qbotd.perception.calibration import ColorCalibration, learn_from_labels
from qbotd.perception.evaluation import Tally, image_intrinsics
from qbotd.perception.learning.fit import Folder, Recipe, fit
from qbotd.perception.learning.samples import LabelledImage
from qbotd.perception.modelfile import VerifierModel
from qbotd.perception.pipeline import VisionPipeline
from qbotd.perception.settings import VisionSettings

MODES = ("calibrated", "uncalibrated")


def assign_folds(folders: Sequence[Folder], k: int) -> list[list[str]]:
    """The dates of each of ``k`` folds (module doc)."""
    sizes: dict[str, int] = {}
    for f in folders:
        sizes[f.group] = sizes.get(f.group, 0) + len(f.images)
    if k < 2 or k > len(sizes):
        raise ValueError(f"--folds must be between 2 and the number of dates ({len(sizes)}), got {k}")
    folds: list[list[str]] = [[] for _ in range(k)]
    load = [0] * k
    for date in sorted(sizes, key=lambda d: (-sizes[d], d)):
        i = min(range(k), key=lambda j: (load[j], j))
        folds[i].append(date)
        load[i] += sizes[date]
    return [sorted(f) for f in folds]


def score_folder(
    folder: Folder,
    model: VerifierModel,
    settings: VisionSettings,
    calibrate: int,
) -> dict[str, Tally]:
    """The folder's images scored calibrated and uncalibrated (module doc)."""
    with_ball = [im for im in folder.images if im.boxes]
    chosen = with_ball[:calibrate]
    names = {im.name for im in chosen}
    rest = [im for im in folder.images if im.name not in names]
    cal: ColorCalibration | None = None
    if chosen:
        cal = learn_from_labels(
            [(im.rgb, max(im.boxes, key=lambda b: b[2] * b[3])) for im in chosen],
            ColorCalibration.from_settings(settings), source=f"first {len(chosen)} of {folder.name}", settings=settings,
        )
    out: dict[str, Tally] = {}
    for mode in MODES:
        tally = Tally()
        pipes: dict[tuple[int, int], VisionPipeline] = {}
        for seq, im in enumerate(rest):
            h, w = im.rgb.shape[:2]
            pipe = pipes.get((w, h))
            if pipe is None:
                pipe = VisionPipeline(settings, image_intrinsics(w, h), CameraMount(), model=model)
                if mode == "calibrated" and cal is not None:
                    pipe.apply_calibration(cal)
                pipes[(w, h)] = pipe
            target = pipe.process(RgbdFrame(im.rgb, np.zeros((0, 0), np.uint16), float(seq), seq, pipe.intrinsics)).target
            tally.add(im.boxes, (target.u_px, target.v_px) if target.detected else None, target.processing_ms)
        out[mode] = tally
    return out


def crossval(
    folders: Sequence[Folder],
    k: int,
    recipe: Recipe,
    settings: VisionSettings,
    *,
    synthetic: Sequence[LabelledImage] = (),
    calibrate: int = 5,
    threads: int = 2,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run the protocol of the module doc; the result dict."""
    # The stills are scored as the model was trained: the recipe's downscale, whatever the
    # robot's config says for its own camera.
    settings = msgspec.structs.replace(settings, method="learned", calibration_file="", downscale=recipe.ds)
    folds = assign_folds(folders, k)
    pooled = {m: Tally() for m in MODES}
    per_set: dict[str, dict[str, Tally]] = {}
    per_folder: dict[str, dict[str, Any]] = {}
    fold_info = []
    for i, dates in enumerate(folds):
        test = [f for f in folders if f.group in dates]
        train_images = [im for f in folders if f.group not in dates for im in f.images] + list(synthetic)
        if progress is not None:
            progress(f"fold {i + 1}/{k}: training on {len(train_images)} images")
        model = fit(train_images, recipe, threads=threads)
        fold_info.append({"dates": dates, "training_images": len(train_images), "test_folders": len(test)})
        for folder in test:
            tallies = score_folder(folder, model, settings, calibrate)
            key = f"{folder.root.name}/{folder.name}"
            per_folder[key] = {"fold": i, **{m: t.summary() for m, t in tallies.items()}}
            sets = per_set.setdefault(folder.root.name, {m: Tally() for m in MODES})
            for m, t in tallies.items():
                _merge(pooled[m], t)
                _merge(sets[m], t)
            if progress is not None:
                c = tallies["calibrated"]
                progress(f"fold {i + 1}/{k}: {key} {c.detected}/{c.with_target} detected, {c.false_detections} false")
    return {
        "folds": fold_info,
        "k": k,
        "calibrate_first": calibrate,
        "recipe": asdict(recipe),
        **{m: pooled[m].summary() for m in MODES},
        "datasets": {name: {m: t.summary() for m, t in sets.items()} for name, sets in sorted(per_set.items())},
        "folders": dict(sorted(per_folder.items())),
    }


def _merge(into: Tally, t: Tally) -> None:
    into.images += t.images
    into.with_target += t.with_target
    into.detected += t.detected
    into.false_detections += t.false_detections
    into.errors_px.extend(t.errors_px)
    into.ms.extend(t.ms)
