"""Colour calibration: the thresholds in use, learning them, and the calibration file.

A ``ColorCalibration`` is what the colour stage thresholds with (see ``qbotd.perception.color``).
It starts as the ``[vision]`` settings' HSV/RGB box and is replaced by a learned one:

* **From labelled frames** (``qbotd vision calibrate``, :func:`learn_from_labels`): pixels inside
  the inner ellipse of each labelled box (normalised radius² ≤ 0.7, so box corners and edges are
  left out) are target samples; pixels outside an ellipse twice the box size — and every pixel of a
  frame labelled "no target" — are background samples.  Both are histogrammed over RGB quantised
  to 16 levels per channel and smoothed with a Gaussian of σ = 1 level (so colours between the
  samples' are not holes); the score of each colour is its likelihood ratio
  P(colour | target) / P(colour | background), stored as ``128 + 16·log2(ratio)``.  Colours with a
  ratio ≥ the chosen threshold (15–120, 30 by default) are target colour; ratios up to one octave
  (``WEAK_OCTAVES``) below it are *weak* target colour, which only extends
  a blob that has target-colour pixels (hysteresis, see ``color.ColorModel``).  Background colours that also occur in the box (carpet seen past a
  partly hidden ball, a robot's black frame) score low, so a loose box does not poison the model.
* **Without labels** (the daemon's recalibration mode, :class:`Recalibrator`): the robot is
  stationary; for each recent frame the recalibrator searches with *relaxed* thresholds — the
  configured hue range widened by ±4, saturation down to 0.7 × the configured minimum, value down
  to 20 (dimming lowers V, not hue or saturation) — for a round blob whose apparent size agrees with its depth (a sphere of the configured
  diameter).  Recent confirmed detections of the running pipeline count as found too.  Where the
  same place is found in at least half the frames, those finds become the labels for
  :func:`learn_from_labels`.  The learned model then tells the ball apart from the rest of the
  current scene in the current light.

Learning from labels also learns the *field rule* (``_field_model``): the dominant chromatic colour
around the labelled balls is the field; if every labelled ball has enough of it around it, the
pipeline rejects candidates without field colour around them (the ball lies on the field).  And
the *glare rule* (``_glare_model``): if no labelled ball has clipped white (a lamp, its flare, a
sunlit wall) around it, the pipeline rejects candidates that have (lens flare and glare sit next
to a light source; in this venue and light the ball does not).  And the *ceiling rule*
(``_ceiling_row``): of the wrong candidates the pipeline accepts in the calibration frames
(each scored by a table learned without it) above every labelled ball, those no farther ball
could look like (bigger than the highest ball, or beside a lamp's glare) mark the ceiling: the
image above the lowest of them (lamps, their flare, the banner above the field), and
candidates there are rejected.  With the field rule comes the *field-coloured rule*: if no labelled ball's own pixels
are mostly field colour, a candidate whose are is a patch of the field, and is rejected.

The calibration file is TOML (``version = 1``); a bad file raises ``ConfigError`` naming the file,
the key and what was expected, like every other config problem.
"""

from __future__ import annotations

import base64
import contextlib
import datetime as _dt
import math
import os
import statistics
import tempfile
import zlib
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import msgspec
import numpy as np
import numpy.typing as npt

from qbotd.core.camera import CameraIntrinsics, CameraMount
from qbotd.core.errors import ConfigError
from qbotd.core.toml import convert, read_toml
from qbotd.perception.blobs import Candidate, evidence_candidates, evidence_contrast
from qbotd.perception.color import (
    SCORE_OFFSET,
    SCORE_PER_OCTAVE,
    decode_lut,
    encode_lut,
    evidence_image,
    score_table_hist,
)
from qbotd.perception.settings import Hue, UInt8, VisionSettings

if TYPE_CHECKING:
    from qbotd.core.observation import TargetObservation
    from qbotd.core.robot import RgbdFrame
    from qbotd.perception.pipeline import Detection

Box = tuple[float, float, float, float]
"""A labelled target: centre u, centre v, width, height — full-resolution pixels."""
FieldModel = dict[str, Any]
"""``ColorCalibration`` keyword arguments of the field rule (``{}`` = no rule)."""

LUT_BITS = 4
RATIO_THRESHOLD = 30.0
WEAK_OCTAVES = 1.0
"""Weak target colour: a likelihood ratio up to 2¹ = 2 times below the strong threshold."""
BACKGROUND_SIGMA = 1.0
SEARCH_HUE_WIDEN = 4
SEARCH_SAT_FACTOR = 0.7
SEARCH_MIN_VALUE = 20


class ColorCalibration(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """The colour model in use; ``color_space`` says which fields apply (see ``color``)."""

    version: Literal[1] = 1
    color_space: Literal["hsv", "rgb", "learned"] = "hsv"
    hsv_lower: tuple[Hue, UInt8, UInt8] = (20, 100, 80)
    hsv_upper: tuple[Hue, UInt8, UInt8] = (35, 255, 255)
    rgb_lower: tuple[UInt8, UInt8, UInt8] = (150, 120, 0)
    rgb_upper: tuple[UInt8, UInt8, UInt8] = (255, 255, 90)
    lut_bits: Annotated[int, msgspec.Meta(ge=3, le=6)] = LUT_BITS
    lut_threshold: UInt8 = 0
    lut_weak_threshold: UInt8 = 0
    """Scores from here up to ``lut_threshold`` are "weak" target colour (0 = no weak level)."""
    lut: str = ""
    """base64 of zlib-compressed uint8 scores, (2**lut_bits)**3 of them, index (r, g, b)."""
    field_hsv_lower: tuple[Hue, UInt8, UInt8] = (0, 0, 0)
    field_hsv_upper: tuple[Hue, UInt8, UInt8] = (179, 255, 255)
    field_min_fraction: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] = 0.0
    """The ball lies on the field: a candidate whose surroundings (``field_context``'s ring) hold
    less than this share of field colour (the HSV box above) is rejected; 0 = no field rule."""
    field_coloured_rule: bool = False
    """With the field rule: no calibration ball's own pixels were mostly field colour, so a
    candidate whose are (``field_coloured``) is a patch of the field, not a ball on it, and is
    rejected."""
    glare_rule: bool = False
    """No calibration ball had clipped white around it (``glare_pixels``): a candidate with at
    least ``GLARE_MIN_PIXELS`` of it there is rejected (lens flare, glare next to a lamp)."""
    ceiling_row_fraction: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] = 0.0
    """Candidates whose centre lies above this row (a fraction of the image height, from the
    top) are rejected: calibration frames' wrong candidates lay above it (or, with none there,
    it lies midway between the image's top edge and the highest ball) and every labelled ball
    below (``_ceiling_row``); 0 = no ceiling rule."""
    evidence_min_contrast: Annotated[float, msgspec.Meta(ge=0.0, le=16.0)] = 0.0
    """Octaves of centre-surround colour evidence a peak needs to become a candidate of the
    full-resolution fallback (``blobs.evidence_candidates``, with ``[vision] evidence_blobs``):
    the strongest peak away from the ball in the calibration frames that the field rule (when
    learned) would keep, each frame scored by a table learned without it; 0 = not learned (no
    evidence candidates)."""
    target_counts: str = ""
    background_counts: str = ""
    """The learned table's colour histograms (base64 of zlib-compressed float32 pixel counts,
    (2**lut_bits)**3 each, index (r, g, b)): what self-training (``[vision] self_training``)
    mixes recent confirmed detections into; "" = not stored (no self-training)."""
    source: str = "settings"
    target_pixels: Annotated[int, msgspec.Meta(ge=0)] = 0
    created: str = ""

    @classmethod
    def from_settings(cls, settings: VisionSettings) -> ColorCalibration:
        """The thresholds written in ``[vision]``."""
        return cls(
            color_space=settings.color_space,
            hsv_lower=settings.hsv_lower,
            hsv_upper=settings.hsv_upper,
            rgb_lower=settings.rgb_lower,
            rgb_upper=settings.rgb_upper,
        )


def _check_lut(cal: ColorCalibration, source: str) -> ColorCalibration:
    if cal.color_space == "learned":
        try:
            decode_lut(cal.lut, cal.lut_bits)
        except (ValueError, zlib.error, UnicodeEncodeError) as exc:  # binascii.Error is a ValueError
            raise ConfigError(
                f"{source}: lut: expected base64 zlib data of {(1 << cal.lut_bits) ** 3} scores "
                f"(written by qbotd vision calibrate): {exc}"
            ) from None
        for key in ("target_counts", "background_counts"):
            try:
                if getattr(cal, key):
                    decode_counts(getattr(cal, key), cal.lut_bits)
            except (ValueError, zlib.error, UnicodeEncodeError) as exc:
                raise ConfigError(
                    f"{source}: {key}: expected base64 zlib data of {(1 << cal.lut_bits) ** 3} float32 "
                    f"counts (written by qbotd vision calibrate): {exc}"
                ) from None
    return cal


def encode_counts(counts: npt.NDArray[np.float64]) -> str:
    """A colour histogram for the calibration file (float32: exact for counts below 2**24)."""
    raw = np.ascontiguousarray(counts, np.float32).tobytes()
    return base64.b64encode(zlib.compress(raw, 9)).decode("ascii")


def decode_counts(text: str, bits: int) -> npt.NDArray[np.float64]:
    """Inverse of :func:`encode_counts`: (2**bits)**3 counts, index (r, g, b) flattened."""
    raw = zlib.decompress(base64.b64decode(text.encode("ascii"), validate=True))
    counts = np.frombuffer(raw, dtype=np.float32)
    if counts.size != (1 << bits) ** 3:
        raise ValueError(f"expected {(1 << bits) ** 3} counts for lut_bits = {bits}, got {counts.size}")
    return counts.astype(np.float64)


def load_calibration(path: Path) -> ColorCalibration:
    """Read a calibration TOML; ``ConfigError`` (file: key: expected …) on any problem."""
    return _check_lut(convert(read_toml(path), ColorCalibration, str(path)), str(path))


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return str(value)


def save_calibration(cal: ColorCalibration, path: Path) -> None:
    """Write ``cal`` as TOML, atomically and without following planted links.

    The text goes to a fresh file in the target's directory whose name nobody can predict
    (``mkstemp``: ``O_CREAT | O_EXCL``, so neither an existing file nor a symlink at that name is
    ever opened), is flushed to disk, and is renamed over ``path`` (``rename`` replaces a link at
    ``path`` itself, never its target).  On any failure the temporary file is removed, ``path`` is
    left as it was, and a :class:`ConfigError` says why (a full disk, a missing directory, …).
    """
    lines = ["# qbotd colour calibration (qbotd vision calibrate / recalibration mode)"]
    for name in cal.__struct_fields__:
        lines.append(f"{name} = {_toml_value(getattr(cal, name))}")
    data = ("\n".join(lines) + "\n").encode("utf-8")
    tmp: str | None = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), 0o644)  # as a plain write would leave it (mkstemp makes 0600)
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        tmp = None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot write calibration: {exc.strerror or exc}") from None
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


def _ellipse_masks(shape: tuple[int, int], box: Box) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """(inner target samples, outer background samples) for one labelled box."""
    cx, cy, w, h = box
    vv, uu = np.ogrid[: shape[0], : shape[1]]
    rx, ry = max(w / 2.0, 0.5), max(h / 2.0, 0.5)
    r2 = ((uu - cx) / rx) ** 2 + ((vv - cy) / ry) ** 2
    return r2 <= 0.7, r2 > 4.0


def _quantise(rgb: npt.NDArray[np.uint8], bits: int) -> npt.NDArray[np.intp]:
    shift = 8 - bits
    q = (rgb >> shift).astype(np.intp)
    return (q[..., 0] << (2 * bits)) | (q[..., 1] << bits) | q[..., 2]


@dataclass(frozen=True, slots=True)
class _FrameCounts:
    """One labelled frame's colour histograms (target, background) and target HSV samples."""

    rgb: npt.NDArray[np.uint8]
    box: Box | None
    target: npt.NDArray[np.float64]
    background: npt.NDArray[np.float64]
    hsv: npt.NDArray[np.uint8] | None


def _counts(rgb: npt.NDArray[np.uint8], box: Box | None, bits: int) -> _FrameCounts:
    import cv2

    n = 1 << (3 * bits)
    index = _quantise(rgb, bits)
    if box is None:
        empty = np.zeros(n, np.float64)
        return _FrameCounts(rgb, None, empty, np.bincount(index.ravel(), minlength=n).astype(np.float64), None)
    inner, outer = _ellipse_masks(rgb.shape[:2], box)
    hsv = np.asarray(cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV), dtype=np.uint8)[inner]
    return _FrameCounts(
        rgb,
        box,
        np.bincount(index[inner], minlength=n).astype(np.float64),
        np.bincount(index[outer], minlength=n).astype(np.float64),
        hsv,
    )


def counts_of(
    rgb: npt.NDArray[np.uint8], box: Box, bits: int
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """(target, background) colour histograms of one frame with a target in ``box``, sampled as
    ``learn_from_labels`` samples its labelled frames (inner ellipse; outside twice the box)."""
    f = _counts(rgb, box, bits)
    return f.target, f.background


def score_table(
    target: npt.NDArray[np.float64], background: npt.NDArray[np.float64], bits: int
) -> npt.NDArray[np.uint8]:
    """The smoothed log-likelihood-ratio table (see module doc) of two colour histograms."""
    from scipy import ndimage

    levels = 1 << bits
    p_target = ndimage.gaussian_filter(target.reshape(levels, levels, levels), 1.0)
    p_background = ndimage.gaussian_filter(background.reshape(levels, levels, levels), BACKGROUND_SIGMA)
    p_target /= max(p_target.sum(), 1e-12)
    p_background /= max(p_background.sum(), 1e-12)
    ratio = p_target / (p_background + 1e-6)
    out: npt.NDArray[np.uint8] = np.clip(
        np.rint(SCORE_OFFSET + SCORE_PER_OCTAVE * np.log2(ratio + 1e-12)), 0, 255
    ).astype(np.uint8)
    return out


def _threshold(ratio: float) -> int:
    return round(SCORE_OFFSET + SCORE_PER_OCTAVE * math.log2(ratio))


def _calibration(
    scores: npt.NDArray[np.uint8],
    choice: tuple[int, float, float],
    base: ColorCalibration | None,
    source: str,
    pixels: int,
    field: FieldModel,
) -> ColorCalibration:
    bits, ratio, weak_octaves = choice
    threshold = _threshold(ratio)
    weak = max(1, threshold - int(SCORE_PER_OCTAVE * weak_octaves)) if weak_octaves > 0 else 0
    return ColorCalibration(
        color_space="learned",
        hsv_lower=base.hsv_lower if base else (20, 100, 40),
        hsv_upper=base.hsv_upper if base else (35, 255, 255),
        rgb_lower=base.rgb_lower if base else (150, 120, 0),
        rgb_upper=base.rgb_upper if base else (255, 255, 90),
        lut_bits=bits,
        lut_threshold=threshold,
        lut_weak_threshold=weak,
        lut=encode_lut(scores),
        source=source,
        target_pixels=pixels,
        created=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        **field,
    )


def _held_out(
    cal: ColorCalibration, frame: _FrameCounts, settings: VisionSettings, *, fallback: bool = False
) -> tuple[Detection, tuple[Candidate, ...]]:
    """The pipeline (``settings``, no depth) with ``cal`` on one held-out labelled frame, and
    with ``fallback`` the candidates of its full-resolution search run regardless
    (``VisionPipeline.fallback_candidates``; else none)."""
    from qbotd.core.camera import CameraMount
    from qbotd.core.robot import RgbdFrame
    from qbotd.perception.evaluation import image_intrinsics
    from qbotd.perception.pipeline import VisionPipeline

    h, w = frame.rgb.shape[:2]
    intr = image_intrinsics(w, h)
    pipe = VisionPipeline(settings, intr, CameraMount())
    pipe.apply_calibration(cal)
    rgbd = RgbdFrame(frame.rgb, np.zeros((0, 0), np.uint16), 0.0, 0, intr)
    det = pipe.process_detailed(rgbd)
    return det, pipe.fallback_candidates(rgbd, det) if fallback else ()


def _fold_score(cal: ColorCalibration, frame: _FrameCounts, settings: VisionSettings) -> tuple[int, float]:
    """(hit − 2·false, margin) of the pipeline with ``cal`` on one held-out labelled frame; the
    margin is the confidence of the best candidate in the box minus that of the best one outside."""
    from qbotd.perception.evaluation import in_box

    det, _ = _held_out(cal, frame, settings)
    t = det.perception.target
    inside = [c.confidence for c in det.candidates if not c.reason and frame.box and in_box(c.u_px, c.v_px, frame.box)]
    outside = [c.confidence for c in det.candidates if not c.reason and not (frame.box and in_box(c.u_px, c.v_px, frame.box))]
    margin = (max(inside) if inside else 0.0) - (max(outside) if outside else 0.0)
    if not t.detected:
        return 0, margin
    hit = frame.box is not None and in_box(t.u_px, t.v_px, frame.box)
    return (1, margin) if hit else (-2, margin)


SELECTION_GRID: tuple[tuple[int, float, float], ...] = tuple(
    (bits, ratio, weak)
    for bits in (4, 5)
    for ratio in (15.0, 30.0, 60.0, 120.0)
    for weak in (0.0, WEAK_OCTAVES)
)
"""(bits per channel, likelihood-ratio threshold, weak octaves) the calibration chooses from.
32 levels keep apart colours that share a 16-level bin (a dimly lit ball and the dark floor
next to it; the bright RoboCup venue's greenish-yellow far balls and its carpet); 16 levels
cover the background better from five frames (in a 32-level table the dark venue's lamps and
vignetted rim, colours no calibration frame showed as background, score as ball), which is
why ``choose_threshold`` prefers them within noise."""


Option = tuple[int, float, float]
"""A ``SELECTION_GRID`` entry: (bits per channel, likelihood-ratio threshold, weak octaves)."""


def _strictness(option: Option) -> tuple[float, int]:
    """Sort key of the grid's options, loosest first: a ratio r with a weak level (seeds ≥ r,
    extended by pixels ≥ r / 2^weak) accepts everything plain r does and less than plain
    r / 2^weak, so per table size the options form a chain of nested masks — 15 weak, 15,
    30 weak, 30, 60 weak, 60, 120 weak, 120."""
    _bits, ratio, weak = option
    return (ratio, 0 if weak > 0 else 1)


def _within_noise(best: Sequence[tuple[int, float]], other: Sequence[tuple[int, float]]) -> bool:
    """Whether ``other``'s fold margins fall short of ``best``'s by no more than one standard
    error: the mean of the paired per-fold differences ≤ their standard deviation / √folds."""
    d = [b[1] - o[1] for b, o in zip(best, other, strict=True)]
    se = statistics.stdev(d) / math.sqrt(len(d)) if len(d) > 1 else 0.0
    return statistics.mean(d) <= se + 1e-12


def choose_threshold(folds: Mapping[Option, Sequence[tuple[int, float]]]) -> Option:
    """The threshold option from its leave-one-out scores (``folds``: option → (hit, margin)
    of each fold, in the same fold order for every option).  The most hits win (a false
    detection costs two); among those, the options of the best-margin option's table size
    whose margins fall short of its by less than their fold-to-fold noise (``_within_noise``:
    the one-standard-error rule of cross-validation) are a plateau the calibration frames
    cannot tell apart, and its centre in the chain of nested masks (``_strictness``) wins —
    the farthest from both ends of what worked — of two middle options the stricter (the
    looser one's extra pixels were not shown to be needed).  Exact ties are such a plateau:
    over the RoboCup random splits always a pair, plain r against 2r with a weak level at r,
    whose hysteresis found no blob without a seed ≥ 2r (docs/vision.md).

    The table size by the same rule, in its usual form: the simplest model within one standard
    error of the best.  If the best option has the finer table (32 levels), the best option of
    the coarser one (16 levels: an eighth of the bins, eight times the samples per bin from the
    same five frames) with as many hits wins when its margins are within noise of the best's;
    the plateau is then taken around it.  In the dark RoboCup venue every calibration that chose
    32 levels on equal hits had found fewer balls than the median split (docs/vision.md)."""
    order = [g for g in SELECTION_GRID if g in folds] or list(folds)
    totals = {g: (sum(h for h, _ in folds[g]), sum(m for _, m in folds[g])) for g in order}
    hits = max(t[0] for t in totals.values())
    top = [g for g in order if totals[g][0] == hits]
    best = max(top, key=lambda g: totals[g][1])
    coarsest = min(g[0] for g in top)
    if best[0] != coarsest:
        simpler = max((g for g in top if g[0] == coarsest), key=lambda g: totals[g][1])
        if _within_noise(folds[best], folds[simpler]):
            best = simpler
    plateau = [g for g in top if g == best or (g[0] == best[0] and _within_noise(folds[best], folds[g]))]
    plateau.sort(key=lambda g: (_strictness(g), order.index(g)))
    return plateau[len(plateau) // 2]


def learn_from_labels(
    samples: Iterable[tuple[npt.NDArray[np.uint8], Box | None]],
    base: ColorCalibration | None = None,
    *,
    source: str = "labels",
    settings: VisionSettings | None = None,
) -> ColorCalibration:
    """Learn a ``learned`` colour model from RGB frames with their target box (None = no target).

    With at least three frames with a target, the threshold pair (strong likelihood ratio, weak
    level) is chosen from ``SELECTION_GRID`` by leave-one-out over the given frames: a model is
    learned from all frames but one and the pipeline (``settings``, no depth) run on the one left
    out; the pair with the most hits (a false detection costs two) wins, and among those the
    margin between the true candidate and the best wrong one decides, up to its fold-to-fold
    noise (:func:`choose_threshold`).  Only the labelled frames are used.

    Raises ``ValueError`` when no frame has a target box with pixels inside it.
    """
    images = list(samples)
    if settings is not None and settings.method == "learned":
        return _colour_only(images, base, source)
    counts = {bits: [_counts(rgb, box, bits) for rgb, box in images] for bits in sorted({g[0] for g in SELECTION_GRID})}
    totals = {bits: (np.sum([f.target for f in fs], axis=0), np.sum([f.background for f in fs], axis=0)) for bits, fs in counts.items()}
    frames = counts[LUT_BITS]
    if totals[LUT_BITS][0].sum() == 0:
        raise ValueError("no labelled target pixels to learn from (every box empty or missing)")
    settings = msgspec.structs.replace(settings or VisionSettings(), calibration_file="")
    if settings.method not in ("scored", "largest"):
        # The choice is about the colour model; circles or motion on stills would only add noise.
        settings = msgspec.structs.replace(settings, method="scored")
    choice: tuple[int, float, float] = (LUT_BITS, RATIO_THRESHOLD, 0.0)
    field = _field_model(frames)
    leave_one_out = sum(f.box is not None for f in frames) >= 3
    # Each frame's table learned without it depends on the table size only, not on the
    # thresholds: one per frame and size serves every grid option, the evidence threshold and
    # the ceiling rule.
    held_tables = {bits: _held_out_tables(fs, *totals[bits], bits) for bits, fs in counts.items()} if leave_one_out else {}
    if leave_one_out:
        folds = {
            grid: [_fold_score(_calibration(table, grid, base, source, 0, field), f, settings) for f, table in held_tables[grid[0]]]
            for grid in SELECTION_GRID
        }
        choice = choose_threshold(folds)
    target, background = totals[choice[0]]
    scores = score_table(target, background, choice[0])
    # The glare rule is learned after the threshold choice and left out of its leave-one-out:
    # there it let looser thresholds win the folds (it removes their glare detections) that do
    # worse on unseen frames (random splits, seeds 0–19: median detection 0.832 instead of 0.855).
    cal = _calibration(scores, choice, base, source, int(target.sum()), {**field, **_glare_model(frames)})
    cal = msgspec.structs.replace(cal, target_counts=encode_counts(target), background_counts=encode_counts(background))
    if leave_one_out:
        threshold = _evidence_threshold(held_tables[choice[0]], field)
        cal = msgspec.structs.replace(cal, evidence_min_contrast=threshold)
        held_out = [
            (f, msgspec.structs.replace(_calibration(table, choice, base, "held out", 0, field), evidence_min_contrast=threshold))
            for f, table in held_tables[choice[0]]
        ]
        cal = msgspec.structs.replace(cal, ceiling_row_fraction=_ceiling_row(held_out, settings))
    hsv = [f.hsv for f in frames if f.hsv is not None]
    lower, upper = _hsv_box(np.vstack(hsv), scores, cal.lut_threshold, choice[0])
    return msgspec.structs.replace(cal, hsv_lower=lower, hsv_upper=upper)


def _colour_only(
    images: list[tuple[npt.NDArray[np.uint8], Box | None]], base: ColorCalibration | None, source: str
) -> ColorCalibration:
    """The learned detector's calibration: the frames' colour histograms (which it mixes into
    its generic table) and the table they give at the default threshold; none of the scored
    method's context rules (the verifier learned what they hand-coded)."""
    frames = [_counts(rgb, box, LUT_BITS) for rgb, box in images]
    target = np.sum([f.target for f in frames], axis=0)
    background = np.sum([f.background for f in frames], axis=0)
    if target.sum() == 0:
        raise ValueError("no labelled target pixels to learn from (every box empty or missing)")
    scores = score_table(target, background, LUT_BITS)
    cal = _calibration(scores, (LUT_BITS, RATIO_THRESHOLD, 0.0), base, source, int(target.sum()), {})
    hsv = [f.hsv for f in frames if f.hsv is not None]
    lower, upper = _hsv_box(np.vstack(hsv), scores, cal.lut_threshold, LUT_BITS)
    return msgspec.structs.replace(
        cal, target_counts=encode_counts(target), background_counts=encode_counts(background), hsv_lower=lower, hsv_upper=upper
    )


EVIDENCE_MIN_OCTAVES = 1.0
"""The evidence threshold is never below one octave of centre-surround contrast."""
EVIDENCE_CHECK = 32
"""Off-ball peaks per calibration frame checked against the field rule, strongest first (most
peaks on a carpet are carpet: field-coloured, see ``field_coloured``)."""


def _held_out_tables(
    frames: list[_FrameCounts], target: npt.NDArray[np.float64], background: npt.NDArray[np.float64], bits: int
) -> list[tuple[_FrameCounts, npt.NDArray[np.uint8]]]:
    """Each frame with the score table learned from the other frames (as an unseen frame will be
    scored); a frame whose removal leaves no target pixels is left out."""
    return [
        (f, score_table(target - f.target, background - f.background, bits))
        for f in frames
        if (target - f.target).sum() > 0
    ]


def _evidence_threshold(held_out: list[tuple[_FrameCounts, npt.NDArray[np.uint8]]], field: FieldModel) -> float:
    """``ColorCalibration.evidence_min_contrast``: the strongest evidence peak outside twice each
    labelled box (anywhere in a frame without a target) that the field rule (if learned) would
    let through — field around it, and not field-coloured itself (``field_coloured``: the
    pipeline drops those peaks too) — each frame scored by the table learned from the other
    frames — as an unseen frame will be — rounded up to 0.05 octave."""
    maxima = [EVIDENCE_MIN_OCTAVES]
    for f, table in held_out:
        contrast = evidence_contrast(evidence_image(f.rgb, score_table_hist(table)))
        if f.box is not None:
            contrast[~_ellipse_masks(f.rgb.shape[:2], f.box)[1]] = np.iinfo(np.int16).min
        strongest = EVIDENCE_MIN_OCTAVES
        for c, value in evidence_candidates(contrast, strongest, EVIDENCE_CHECK):
            if "field_min_fraction" not in field:
                strongest = value
                break
            lower, upper = field["field_hsv_lower"], field["field_hsv_upper"]
            if not field_coloured(f.rgb, c, lower, upper) and field_share(
                f.rgb, c.u_px, c.v_px, c.radius_px, lower, upper
            ) >= field["field_min_fraction"]:
                strongest = value
                break
        maxima.append(strongest)
    return math.ceil(max(maxima) * 20.0) / 20.0


FIELD_MIN_SATURATION = 50
FIELD_MIN_VALUE = 30
FIELD_HUE_MARGIN = 4
FIELD_ON_SHARE = 0.2
"""The field rule is learned only if every calibration ball has at least this share of field
colour around it (the field is visible in this venue and light)."""
FIELD_KEEP = 0.25
"""A candidate needs at least this fraction of the smallest field share seen in calibration."""


def field_ring(shape: tuple[int, ...], u_px: float, v_px: float, radius_px: float) -> tuple[
    tuple[int, int, int, int, int], npt.NDArray[np.bool_]
]:
    """((x0, y0, x1, y1, step) crop, ring mask of the crop's every ``step``-th pixel): the
    surroundings of a ball of ``radius_px`` at (u, v) — the annulus from 1.5 radii to
    max(3 radii, 1.5 radii + 8 px), clipped to the image.  Big rings are sampled on a grid of
    about 32 × 32 points (a share needs no more, and a poster-sized ring costs no more)."""
    inner = 1.5 * radius_px
    outer = max(3.0 * radius_px, inner + 8.0)
    step = max(1, int(outer // 16))
    x0, y0 = max(0, int(u_px - outer)), max(0, int(v_px - outer))
    x1, y1 = min(shape[1], int(u_px + outer) + 1), min(shape[0], int(v_px + outer) + 1)
    vv, uu = np.ogrid[y0:y1:step, x0:x1:step]
    d2 = (uu - u_px) ** 2 + (vv - v_px) ** 2
    return (x0, y0, x1, y1, step), (d2 >= inner * inner) & (d2 <= outer * outer)


def field_share(
    rgb: npt.NDArray[np.uint8],
    u_px: float,
    v_px: float,
    radius_px: float,
    lower: tuple[int, int, int],
    upper: tuple[int, int, int],
) -> float:
    """Share of the ring around (u, v) (``field_ring``) whose colour is in the field's HSV box."""
    return hsv_box_share(ring_hsv(rgb, u_px, v_px, radius_px), lower, upper)


def hsv_box_share(pixels: npt.NDArray[np.uint8], lower: tuple[int, int, int], upper: tuple[int, int, int]) -> float:
    """Share of HSV pixels (N × 3) inside the inclusive box [lower, upper] (0 for none)."""
    import cv2

    if pixels.shape[0] == 0:
        return 0.0
    inside = np.asarray(cv2.inRange(np.ascontiguousarray(pixels).reshape(-1, 1, 3), lower, upper), np.uint8) > 0
    return float(inside.mean())


def ring_hsv(rgb: npt.NDArray[np.uint8], u_px: float, v_px: float, radius_px: float) -> npt.NDArray[np.uint8]:
    """HSV values (N × 3) of the ``field_ring`` samples around (u, v)."""
    import cv2

    (x0, y0, x1, y1, step), ring = field_ring(rgb.shape, u_px, v_px, radius_px)
    hsv = cv2.cvtColor(np.ascontiguousarray(rgb[y0:y1:step, x0:x1:step]), cv2.COLOR_RGB2HSV)
    return np.asarray(hsv, np.uint8)[ring]


def _field_model(frames: list[_FrameCounts]) -> FieldModel:
    """The field rule from the labelled balls' surroundings: the field is the dominant chromatic
    colour there — hue between the chromatic ring pixels' quartiles (± ``FIELD_HUE_MARGIN``),
    saturation and value above their 10th percentiles.  The rule is on only if every labelled
    ball shows ≥ ``FIELD_ON_SHARE`` of it; a candidate then needs ``FIELD_KEEP`` × the smallest
    share seen.  Returns ColorCalibration field values ({} = no rule)."""
    balls = [(f.rgb, f.box) for f in frames if f.box is not None]
    rings = [ring_hsv(rgb, cx, cy, max(w, h) / 2.0) for rgb, (cx, cy, w, h) in balls]
    if not rings:
        return {}
    pixels = np.vstack(rings)
    chromatic = pixels[(pixels[:, 1] >= FIELD_MIN_SATURATION) & (pixels[:, 2] >= FIELD_MIN_VALUE)]
    if chromatic.shape[0] < 50:
        return {}
    q25, q75 = np.percentile(chromatic[:, 0], [25, 75])
    lower = (max(0, int(q25) - FIELD_HUE_MARGIN), int(np.percentile(chromatic[:, 1], 10)), int(np.percentile(chromatic[:, 2], 10)))
    upper = (min(179, int(q75) + FIELD_HUE_MARGIN), 255, 255)
    shares = [field_share(rgb, box[0], box[1], max(box[2], box[3]) / 2.0, lower, upper) for rgb, box in balls]
    if min(shares) < FIELD_ON_SHARE:
        return {}
    # The field-coloured rule needs field and ball told apart by colour: no labelled ball's own
    # pixels (the inner ellipse) may be mostly field colour (a far ball blended into the carpet).
    ball_pixels = [f.hsv for f in frames if f.hsv is not None]
    return {
        "field_hsv_lower": lower,
        "field_hsv_upper": upper,
        "field_min_fraction": round(FIELD_KEEP * min(shares), 3),
        "field_coloured_rule": not any(hsv_box_share(hsv, lower, upper) >= FIELD_COLOURED for hsv in ball_pixels),
    }


FIELD_COLOURED = 0.5
"""A blob at least half of whose own pixels are field colour is field (``field_coloured``)."""


def field_coloured(
    rgb: npt.NDArray[np.uint8], c: Candidate, lower: tuple[int, int, int], upper: tuple[int, int, int]
) -> bool:
    """Whether at least ``FIELD_COLOURED`` of the candidate's own pixels (its ``component`` in its
    box) are in the field's HSV box: a patch of the field itself, not a ball on it.  The colour
    evidence of a far ball blended into the carpet peaks where its pixels are greenish yellow;
    most other evidence peaks on a carpet are patches of the carpet (hue of the field, measured:
    55–65 against 23–47 for the balls' peaks in the bright venue); so are colour blobs of a
    carpet its camera renders lighter (``ColorCalibration.field_coloured_rule``).  False without
    a component."""
    import cv2

    if c.component is None:
        return False
    x, y, w, h = c.bbox
    own = c.component > 0
    if own.shape != (h, w) or not own.any():
        return False
    hsv = cv2.cvtColor(np.ascontiguousarray(rgb[y : y + h, x : x + w]), cv2.COLOR_RGB2HSV)
    inside = np.asarray(cv2.inRange(hsv, lower, upper), np.uint8) > 0
    return float(inside[own].mean()) >= FIELD_COLOURED


CLIPPED_LEVEL = 245
"""A pixel with every channel at least this is clipped white: a light source or its glare."""
GLARE_INNER = 1.2
GLARE_OUTER = 4.0
GLARE_OUTER_MIN_PX = 16.0
"""The glare ring around a ball of radius r: from 1.2 r (past the ball's own specular highlight)
to max(4 r, r + 16 px) (a lamp's flare reaches a few ball radii)."""
GLARE_MIN_PIXELS = 5
"""With the glare rule, a candidate with at least this many clipped pixels in its ring is
rejected (a few pixels are JPEG noise, not a lamp; 1 and 20 measured the same)."""


def glare_pixels(rgb: npt.NDArray[np.uint8], u_px: float, v_px: float, radius_px: float) -> int:
    """Clipped-white pixels (``CLIPPED_LEVEL``) in the ring from ``GLARE_INNER`` radii to
    max(``GLARE_OUTER`` radii, radius + ``GLARE_OUTER_MIN_PX``) around (u, v)."""
    import cv2

    outer = max(GLARE_OUTER * radius_px, radius_px + GLARE_OUTER_MIN_PX)
    x0, y0 = max(0, int(u_px - outer)), max(0, int(v_px - outer))
    x1, y1 = min(rgb.shape[1], int(u_px + outer) + 1), min(rgb.shape[0], int(v_px + outer) + 1)
    if x1 <= x0 or y1 <= y0:
        return 0
    crop = np.ascontiguousarray(rgb[y0:y1, x0:x1])
    clipped = np.asarray(cv2.inRange(crop, (CLIPPED_LEVEL,) * 3, (255,) * 3), np.uint8) > 0
    if not clipped.any():
        return 0
    vv, uu = np.ogrid[y0:y1, x0:x1]
    d2 = (uu - u_px) ** 2 + (vv - v_px) ** 2
    ring = (d2 >= (GLARE_INNER * radius_px) ** 2) & (d2 <= outer * outer)
    return int(np.count_nonzero(clipped & ring))


def _ceiling_row(held_out: list[tuple[_FrameCounts, ColorCalibration]], settings: VisionSettings) -> float:
    """``ColorCalibration.ceiling_row_fraction``: the pipeline runs on each labelled frame with
    its ``held_out`` calibration (the chosen thresholds, a table learned from the other frames:
    as an unseen frame will be), and its full-resolution fallback search once more whether or
    not the coarse search was sure (``VisionPipeline.fallback_candidates``: in an unseen frame
    with a less clear ball that search runs, and its wrong candidates are others); the
    candidates either accepts away from the ball (outside twice the box; in a frame without a
    ball, all of them) are wrong ones.
    Of those that end (centre row + radius) above the top of every labelled ball and cannot be a
    farther ball on the floor — bigger than the highest labelled ball (a ball farther away on
    the field lies higher and looks smaller), or with a lamp's clipped white around it
    (``glare_pixels`` ≥ ``GLARE_MIN_PIXELS``) — the lowest bottom, as a fraction of the image
    height, is the ceiling; if there is none, the image's top edge is the nearest thing above the
    balls known not to be one, and the ceiling lies midway between it and the highest ball's top
    (0, no rule, only without a labelled ball).  Wrong candidates lower than every
    ball (a robot part) say nothing about the ceiling, and neither do small ones without glare
    above the balls (a yellow shirt in the audience at the field's edge, where the next frame's
    far ball may lie): both are ignored.  Dark RoboCup venue: the wrong candidates that count
    are ceiling lamps and lens flare in the top fifth of the image; bright venue: the banner
    above the field, bigger than any far ball (docs/vision.md has how often each variant
    learns the rule)."""
    from qbotd.perception.evaluation import in_box

    wrong: list[tuple[_FrameCounts, Candidate]] = []
    balls: list[tuple[float, float]] = []  # (top as a fraction of the height, radius in px)
    for f, cal in held_out:
        near: Box = (0.0, 0.0, 0.0, 0.0)  # a frame without a ball: every accepted candidate is wrong
        if f.box is not None:
            cx, cy, bw, bh = f.box
            balls.append(((cy - max(bw, bh) / 2.0) / f.rgb.shape[0], max(bw, bh) / 2.0))
            near = (cx, cy, 2.0 * bw, 2.0 * bh)
        det, fine = _held_out(cal, f, settings, fallback=True)
        wrong.extend(
            (f, c)
            for c in det.candidates + fine
            if not c.reason and not (f.box is not None and in_box(c.u_px, c.v_px, near))
        )
    if not balls:
        return 0.0
    top, radius = min(balls)
    # Wrong candidates as low as a ball (a robot part) say nothing about the ceiling; nor do
    # those above every labelled ball that a farther ball could look like (no bigger than the
    # highest ball, no lamp beside them).
    above = [
        bottom
        for f, c in wrong
        if (bottom := (c.v_px + c.radius_px) / f.rgb.shape[0]) < top
        and (c.radius_px > radius or glare_pixels(f.rgb, c.u_px, c.v_px, c.radius_px) >= GLARE_MIN_PIXELS)
    ]
    if not above:
        # Nothing seen above the balls: the image's top edge is the nearest "not ball" above
        # them, and the ceiling lies midway (the largest margin to both).
        return round(top / 2.0, 4)
    return round(float(max(above)), 4)


GLARE_MIN_BALLS = 3
"""The glare rule needs at least this many labelled balls (one clean ball says little)."""


def _glare_model(frames: list[_FrameCounts]) -> dict[str, bool]:
    """``{"glare_rule": True}`` if at least ``GLARE_MIN_BALLS`` labelled balls and none of them
    has clipped white around it (``glare_pixels`` < ``GLARE_MIN_PIXELS``), else ``{}``.  RoboCup
    frames: on in the bright venue, off in the dark one (many of its balls have clipped pixels
    around them), in every calibration split measured (docs/vision.md)."""
    balls = [(f.rgb, f.box) for f in frames if f.box is not None]
    if len(balls) < GLARE_MIN_BALLS:
        return {}
    for rgb, (cx, cy, w, h) in balls:
        if glare_pixels(rgb, cx, cy, max(w, h) / 2.0) >= GLARE_MIN_PIXELS:
            return {}
    return {"glare_rule": True}


def _hsv_box(
    hsv: npt.NDArray[np.uint8], scores: npt.NDArray[np.uint8], threshold: int, bits: int
) -> tuple[tuple[int, int, int], tuple[int, int, int]]:
    """An HSV box (2nd–98th percentile) of the target samples the learned model accepts: a readable
    summary, and what ``color_space = "hsv"`` falls back to if an operator switches it."""
    import cv2

    rgb = np.asarray(cv2.cvtColor(hsv.reshape(-1, 1, 3), cv2.COLOR_HSV2RGB), dtype=np.uint8).reshape(-1, 3)
    keep = scores.ravel()[_quantise(rgb, bits)] >= threshold
    chosen = hsv[keep] if keep.sum() >= 10 else hsv
    lo = np.percentile(chosen, 2, axis=0)
    hi = np.percentile(chosen, 98, axis=0)
    lower = (int(lo[0]), int(lo[1]), int(lo[2]))
    upper = (int(hi[0]), int(hi[1]), int(hi[2]))
    return lower, upper


def relaxed_search_calibration(settings: VisionSettings) -> ColorCalibration:
    """The recalibrator's search thresholds: configured hue ±4, S ≥ 0.7 × the minimum, V ≥ 20."""
    lo, hi = settings.hsv_lower, settings.hsv_upper
    h_lo, h_hi = (lo[0] - SEARCH_HUE_WIDEN) % 180, (hi[0] + SEARCH_HUE_WIDEN) % 180
    return ColorCalibration(
        color_space="hsv",
        hsv_lower=(h_lo, int(lo[1] * SEARCH_SAT_FACTOR), min(lo[2], SEARCH_MIN_VALUE)),
        hsv_upper=(h_hi, 255, 255),
        source="relaxed search",
    )


@dataclass(frozen=True, slots=True)
class _Find:
    rgb: npt.NDArray[np.uint8]
    box: Box | None


class Recalibrator:
    """Adapts the colour model to the current light while the robot stands still.

    Feed it frames with :meth:`add` (optionally with the running pipeline's observation of that
    frame); :meth:`result` returns a new ``ColorCalibration`` once the target was found
    consistently, else None.  Pure processing: the daemon decides when to start, stop and save.
    """

    def __init__(
        self,
        settings: VisionSettings,
        intrinsics: CameraIntrinsics,
        mount: CameraMount,
        *,
        max_frames: int = 10,
        min_confidence: float = 0.5,
    ) -> None:
        from qbotd.perception.pipeline import VisionPipeline
        search = msgspec.structs.replace(settings, method="scored", calibration_file="", min_confidence=min_confidence)
        self._search = VisionPipeline(search, intrinsics, mount)
        self._search.apply_calibration(relaxed_search_calibration(settings))
        self._settings = settings
        self._min_confidence = min_confidence
        self._finds: deque[_Find] = deque(maxlen=max_frames)

    def add(self, frame: RgbdFrame, observation: TargetObservation | None = None) -> None:
        """Take one frame; a confident ``observation`` of it by the running pipeline is used as is."""
        if observation is not None and observation.detected and observation.confidence >= self._min_confidence:
            d = 2.0 * observation.radius_px
            self._finds.append(_Find(frame.rgb, (observation.u_px, observation.v_px, d, d)))
            return
        target = self._search.process(frame).target
        if target.detected:
            d = 2.0 * target.radius_px
            self._finds.append(_Find(frame.rgb, (target.u_px, target.v_px, d, d)))
        else:
            self._finds.append(_Find(frame.rgb, None))

    @property
    def frames(self) -> int:
        """Frames taken since construction or the last :meth:`reset` (at most ``max_frames``)."""
        return len(self._finds)

    def reset(self) -> None:
        """Forget every frame (a new recalibration run)."""
        self._finds.clear()

    def result(self, min_frames: int = 3) -> ColorCalibration | None:
        """A calibration learned from the consistent finds, or None if the target was not found in
        at least ``min_frames`` frames at one place (within two radii of the median position)."""
        boxes = [f.box for f in self._finds if f.box is not None]
        if len(boxes) < min_frames or len(boxes) * 2 < len(self._finds):
            return None
        mu = float(np.median([b[0] for b in boxes]))
        mv = float(np.median([b[1] for b in boxes]))
        consistent = [
            f for f in self._finds if f.box is not None and math.hypot(f.box[0] - mu, f.box[1] - mv) <= 2.0 * f.box[2]
        ]
        if len(consistent) < min_frames:
            return None
        base = ColorCalibration.from_settings(self._settings)
        return learn_from_labels(
            ((f.rgb, f.box) for f in consistent), base, source="recalibration", settings=self._settings
        )
