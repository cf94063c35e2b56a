"""Evaluating the detector on labelled images (``qbotd vision eval``) and the labels file.

Labels use the columns of ``robocup-msl/ball_boxes_pixels.csv``:
``image,img_w,img_h,ball_cx,ball_cy,ball_w,ball_h`` — image path relative to the images
directory, box centre and size in pixels, empty box fields = no target in that image.

Several rows may name one image (one per labelled ball); each *image* is scored once
(:class:`ImageLabels` holds all of its boxes).  Metrics (per run and per subset = directory of
the image):

* ``detected``: images with a target whose detection's centroid lies inside any of its labelled
  ball boxes; ``detection_rate`` = detected / ``with_target``.
* ``false_detections``: a detection outside every ball box of its image (in an image without a
  ball: any detection); ``false_detection_rate`` = false_detections / ``images``.  An image with
  a ball and no detection is a miss, neither hit nor false.
* ``centroid_error_px_median``: distance of the centroid from the centre of the box it lies in
  (the nearest such centre), over the detected.
* ``ms_per_frame_median``: the pipeline's own processing time per frame.

Calibration protocol (``calibrate_first = N``): per subset, the first N images *with* a target in
sorted path order are the calibration frames (the recalibration mode's few labelled frames); they
are excluded from that subset's evaluation.  No other choice is made per frame.

Other splits (``calibrate_sample = N, seed = K``): per subset, N images with a target drawn at
random (``numpy.random.default_rng(K)``, in sorted subset order) calibrate instead, the rest are
evaluated.  ``evaluate_seeds`` repeats that over several seeds and reports the spread, so a
number is not the luck of one split.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

from qbotd.core.camera import CameraIntrinsics, CameraMount
from qbotd.core.robot import RgbdFrame
from qbotd.perception.calibration import Box, ColorCalibration, learn_from_labels
from qbotd.perception.errors import FrameError
from qbotd.perception.frames import read_rgb
from qbotd.core.observation import TargetObservation
from qbotd.perception.pipeline import VisionPipeline
from qbotd.perception.settings import VisionSettings

COLUMNS = ("image", "img_w", "img_h", "ball_cx", "ball_cy", "ball_w", "ball_h")


@dataclass(frozen=True, slots=True)
class Label:
    image: str
    box: Box | None

    @property
    def subset(self) -> str:
        return str(PurePosixPath(self.image).parent)


def read_labels(path: Path) -> list[Label]:
    """Parse a labels CSV; ``ValueError`` naming the file and line for anything malformed."""
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            missing = [c for c in COLUMNS if c not in (reader.fieldnames or [])]
            if missing:
                raise ValueError(f"{path}: missing column(s) {', '.join(missing)} (expected {','.join(COLUMNS)})")
            out = []
            for line, row in enumerate(reader, start=2):
                fields = [row[k] or "" for k in ("ball_cx", "ball_cy", "ball_w", "ball_h")]
                if not row["image"]:
                    raise ValueError(f"{path}:{line}: empty image path")
                if all(not f.strip() for f in fields):
                    out.append(Label(row["image"], None))
                    continue
                try:
                    cx, cy, w, h = (float(f) for f in fields)
                except ValueError:
                    raise ValueError(f"{path}:{line}: box fields must be numbers or all empty, got {fields}") from None
                if not (w > 0 and h > 0 and math.isfinite(cx) and math.isfinite(cy)):
                    raise ValueError(f"{path}:{line}: box must have a finite centre and size > 0")
                out.append(Label(row["image"], (cx, cy, w, h)))
    except OSError as exc:
        raise ValueError(f"{path}: cannot read labels: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a UTF-8 CSV file") from None
    return sorted(out, key=lambda lab: lab.image)


@dataclass(frozen=True, slots=True)
class ImageLabels:
    """Every labelled ball box of one image (``boxes`` empty: no ball in it)."""

    image: str
    boxes: tuple[Box, ...]

    @property
    def subset(self) -> str:
        return str(PurePosixPath(self.image).parent)

    @property
    def box(self) -> Box | None:
        """The biggest ball box (what a one-box consumer, such as calibration, learns from)."""
        return max(self.boxes, key=lambda b: b[2] * b[3]) if self.boxes else None


def group_by_image(labels: Sequence[Label]) -> list[ImageLabels]:
    """One :class:`ImageLabels` per image, in sorted image order (rows without a box add none)."""
    boxes: dict[str, list[Box]] = {}
    for lab in labels:
        found = boxes.setdefault(lab.image, [])
        if lab.box is not None:
            found.append(lab.box)
    return [ImageLabels(image, tuple(b)) for image, b in sorted(boxes.items())]


L = TypeVar("L", Label, ImageLabels)


def split_calibration(labels: Sequence[L], first: int) -> tuple[dict[str, list[L]], list[L]]:
    """(calibration frames per subset, evaluation frames) under the documented protocol."""
    calib: dict[str, list[L]] = {}
    rest: list[L] = []
    for lab in labels:
        chosen = calib.setdefault(lab.subset, [])
        if lab.box is not None and len(chosen) < first:
            chosen.append(lab)
        else:
            rest.append(lab)
    return calib, rest


def sample_calibration(labels: Sequence[L], count: int, seed: int) -> tuple[dict[str, list[L]], list[L]]:
    """Like ``split_calibration`` but each subset's ``count`` calibration frames (with a target)
    are drawn at random with ``seed``; the subsets are drawn in sorted order from one generator."""
    rng = np.random.default_rng(seed)
    subsets = sorted({lab.subset for lab in labels})
    chosen: set[str] = set()
    calib: dict[str, list[L]] = {}
    for subset in subsets:
        pool = [lab for lab in labels if lab.subset == subset and lab.box is not None]
        picks = sorted(rng.choice(len(pool), size=min(count, len(pool)), replace=False).tolist()) if pool else []
        calib[subset] = [pool[i] for i in picks]
        chosen.update(pool[i].image for i in picks)
    return calib, [lab for lab in labels if lab.image not in chosen]


def in_box(u_px: float, v_px: float, box: Box) -> bool:
    """Whether a point lies inside a labelled box (edges included)."""
    return abs(u_px - box[0]) <= box[2] / 2 and abs(v_px - box[1]) <= box[3] / 2


def judge(boxes: Sequence[Box], found: tuple[float, float] | None) -> tuple[str, float]:
    """(outcome, centroid error px) of one image's detection: ``hit`` inside any ball box (error
    to the nearest centre of a box it lies in), ``false`` outside every box, ``miss`` (a ball
    and no detection), ``correct_reject`` (neither); the error is NaN unless a hit."""
    if found is None:
        return ("miss" if boxes else "correct_reject"), math.nan
    u, v = found
    errors = [math.hypot(u - b[0], v - b[1]) for b in boxes if in_box(u, v, b)]
    return ("hit", min(errors)) if errors else ("false", math.nan)


def image_intrinsics(width_px: int, height_px: int) -> CameraIntrinsics:
    """Nominal intrinsics for an image from an unknown camera: Kinect focal length scaled to the
    width, principal point at the centre (bearings are then approximate; detection is unaffected)."""
    f = 525.0 * width_px / 640.0
    return CameraIntrinsics(width_px, height_px, f, f, (width_px - 1) / 2.0, (height_px - 1) / 2.0)


@dataclass
class Tally:
    images: int = 0
    with_target: int = 0
    detected: int = 0
    false_detections: int = 0
    errors_px: list[float] = field(default_factory=list)
    ms: list[float] = field(default_factory=list)

    def add(self, boxes: Sequence[Box], found: tuple[float, float] | None, ms: float) -> str:
        """Count one image (all its ball boxes); returns its outcome (:func:`judge`)."""
        outcome, error = judge(boxes, found)
        self.images += 1
        self.ms.append(ms)
        if boxes:
            self.with_target += 1
        if outcome == "hit":
            self.detected += 1
            self.errors_px.append(error)
        elif outcome == "false":
            self.false_detections += 1
        return outcome

    def summary(self) -> dict[str, float | int | None]:
        return {
            "images": self.images,
            "with_target": self.with_target,
            "detected": self.detected,
            "detection_rate": self.detected / self.with_target if self.with_target else None,
            "false_detections": self.false_detections,
            "false_detection_rate": self.false_detections / self.images if self.images else None,
            "centroid_error_px_median": float(np.median(self.errors_px)) if self.errors_px else None,
            "ms_per_frame_median": float(np.median(self.ms)) if self.ms else None,
        }


@dataclass(frozen=True, slots=True)
class ImageResult:
    """One scored image, for ``evaluate``'s ``on_image`` (per-image files, contact sheets)."""

    labels: ImageLabels
    outcome: str
    target: TargetObservation
    error_px: float
    rgb: npt.NDArray[np.uint8]


def evaluate(
    images_dir: Path,
    labels: Sequence[Label],
    settings: VisionSettings,
    *,
    calibration: ColorCalibration | None = None,
    calibrate_first: int = 0,
    calibrate_sample: int = 0,
    seed: int = 0,
    on_image: Callable[[ImageResult], None] | None = None,
) -> dict[str, object]:
    """Run the pipeline over the labelled images, each image once; the metrics dict (see module
    doc), with a ``subsets`` breakdown.  ``calibrate_first`` or ``calibrate_sample`` (with
    ``seed``) selects the per-subset calibration frames (module doc).  ``FrameError`` for an
    unreadable image."""
    if calibrate_first > 0 and calibrate_sample > 0:
        raise ValueError("calibrate from the first frames or from a random sample, not both")
    images = group_by_image(labels)
    if calibrate_sample > 0:
        calib, todo = sample_calibration(images, calibrate_sample, seed)
    elif calibrate_first > 0:
        calib, todo = split_calibration(images, calibrate_first)
    else:
        calib, todo = {}, list(images)
    cals: dict[str, ColorCalibration | None] = {}
    for subset, chosen in calib.items():
        if chosen:
            frames = [(read_rgb(images_dir / lab.image), lab.box) for lab in chosen]
            cals[subset] = learn_from_labels(frames, calibration, source=f"first {len(chosen)} of {subset}", settings=settings)
    total = Tally()
    per_subset: dict[str, Tally] = {}
    pipelines: dict[tuple[str, int, int], VisionPipeline] = {}
    for seq, lab in enumerate(todo):
        rgb = read_rgb(images_dir / lab.image)
        h, w = rgb.shape[:2]
        key = (lab.subset if lab.subset in cals else "", w, h)
        pipe = pipelines.get(key)
        if pipe is None:
            pipe = VisionPipeline(settings, image_intrinsics(w, h), CameraMount())
            cal = cals.get(lab.subset) or calibration
            if cal is not None:
                pipe.apply_calibration(cal)
            pipelines[key] = pipe
        empty = np.zeros((0, 0), np.uint16)
        target = pipe.process(RgbdFrame(rgb, empty, float(seq), seq, pipe.intrinsics)).target
        found = (target.u_px, target.v_px) if target.detected else None
        outcome = total.add(lab.boxes, found, target.processing_ms)
        per_subset.setdefault(lab.subset, Tally()).add(lab.boxes, found, target.processing_ms)
        if on_image is not None:
            on_image(ImageResult(lab, outcome, target, judge(lab.boxes, found)[1], rgb))
    result: dict[str, object] = dict(total.summary())
    result["method"] = settings.method
    if calibrate_sample > 0:
        result["seed"] = seed
    result["calibration_frames"] = {k: [lab.image for lab in v] for k, v in calib.items()}
    result["subsets"] = {k: t.summary() for k, t in sorted(per_subset.items())}
    return result


SPREAD_KEYS = ("detection_rate", "false_detection_rate", "centroid_error_px_median")


def evaluate_seeds(
    images_dir: Path,
    labels: Sequence[Label],
    settings: VisionSettings,
    *,
    count: int,
    seeds: Sequence[int],
    calibration: ColorCalibration | None = None,
) -> dict[str, object]:
    """``evaluate`` with ``calibrate_sample = count`` once per seed: ``runs`` (seed and the
    headline metrics of each, overall and per subset) and ``spread`` ({"all" or subset: {metric:
    {min, median, max}}} over the runs) for ``SPREAD_KEYS``."""
    runs: list[dict[str, Any]] = []
    for seed in seeds:
        r = evaluate(images_dir, labels, settings, calibration=calibration, calibrate_sample=count, seed=seed)
        subsets: dict[str, dict[str, object]] = r["subsets"]  # type: ignore[assignment]
        runs.append({"seed": seed, "all": _headline(r), **{k: _headline(v) for k, v in subsets.items()}})
    parts = [k for k in runs[0] if k != "seed"] if runs else []
    spread = {part: {key: _spread([run[part][key] for run in runs]) for key in SPREAD_KEYS} for part in parts}
    return {"calibrate_sample": count, "seeds": list(seeds), "method": settings.method, "runs": runs, "spread": spread}


def _spread(values: list[Any]) -> dict[str, float | None]:
    """min, median and max of the values that are not None (all None without any)."""
    known = [float(v) for v in values if v is not None]
    if not known:
        return {"min": None, "median": None, "max": None}
    return {"min": min(known), "median": float(np.median(known)), "max": max(known)}


def _headline(r: dict[str, object]) -> dict[str, object]:
    return {k: r[k] for k in ("images", "with_target", "detected", "false_detections", *SPREAD_KEYS)}


def check_images_exist(images_dir: Path, labels: Sequence[Label]) -> None:
    """``FrameError`` naming the first labelled image that is not a file under ``images_dir``."""
    for lab in labels:
        if not (images_dir / lab.image).is_file():
            raise FrameError(f"{images_dir / lab.image}: no such file (listed in the labels)")
