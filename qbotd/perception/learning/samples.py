"""Training samples for the verifier: labelled images → patches, labels, regression targets.

Pure numpy/OpenCV (no training stack), so crossval and training share it and tests can run it.

* :class:`LabelledImage`: an RGB image, its ball boxes (centre u, v, width, height in px) and its
  *group* (the session's date: cross-validation never splits a group).
* :func:`colour_counts`: ball pixels (inside the inner ellipse of each box, normalised radius²
  ≤ 0.7) and background pixels (outside twice every box; all of an image without a ball), as
  colour histograms — what the generic :class:`~qbotd.perception.colortable.ColourTable` is
  learned from.
* :func:`build`: for every image, its ``top`` proposals under a table, each labelled: positive if
  its centre lies inside a ball box and its radius is within ×``SCALE_RANGE`` of the box's half side (the
  regression targets then point at that box's centre and size), ignored if inside a box at a
  wrong scale, negative otherwise — every session's own hard negatives.  Each ball also adds
  ``jitter`` windows around its true circle (centre ±``JITTER_CENTRE`` radii, radius ×e^±0.35),
  so a ball the proposals missed still teaches the network (and the corrections learn to
  bring an off-centre window onto the ball).  Every sample's window is augmented
  with probability ``augment`` — brightness, white balance, blur, JPEG quality, scale, and
  (balls only) partial occlusion — with one seeded generator, positives and negatives alike (so
  an augmentation is never itself a cue).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from qbotd.perception.colortable import BINS, ColourTable, histogram
from qbotd.perception.detector import shrink
from qbotd.perception.proposals import Proposal, propose
from qbotd.perception.verifier import extract, network_input

Box = tuple[float, float, float, float]
JITTER_CENTRE = 0.4
JITTER_SCALE = 0.6
SCALE_RANGE = 2.0
"""A proposal is a positive if its radius is within this factor of the ball's half side."""
POSITIVE_CENTRE = 0.3
POSITIVE_SCALE = 0.4
"""A jittered window is a positive if its centre is within this many radii of the ball's and
its log radius within this of the ball's; farther ones only teach the corrections
(label ``REGRESSION_ONLY``)."""
REGRESSION_ONLY = -1.0


@dataclass(frozen=True, slots=True)
class LabelledImage:
    rgb: npt.NDArray[np.uint8]
    boxes: tuple[Box, ...]
    group: str
    name: str = ""


@dataclass(frozen=True, slots=True)
class Samples:
    """Network inputs (N × 4 × p × p float32), labels (N: 1 ball, 0 not, ``REGRESSION_ONLY``),
    correction targets (N × 3)."""

    x: npt.NDArray[np.float32]
    y: npt.NDArray[np.float32]
    target: npt.NDArray[np.float32]

    @property
    def positives(self) -> int:
        return int((self.y > 0.5).sum())


def ellipse_masks(shape: tuple[int, ...], boxes: Sequence[Box]) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """(ball pixels, background pixels) of an image with these boxes (module doc)."""
    h, w = shape[0], shape[1]
    inner = np.zeros((h, w), bool)
    outer = np.ones((h, w), bool)
    for cx, cy, bw, bh in boxes:
        x0, x1 = max(0, int(cx - bw) - 1), min(w, int(cx + bw) + 2)
        y0, y1 = max(0, int(cy - bh) - 1), min(h, int(cy + bh) + 2)
        vv, uu = np.ogrid[y0:y1, x0:x1]
        r2 = ((uu - cx) / max(bw / 2, 0.5)) ** 2 + ((vv - cy) / max(bh / 2, 0.5)) ** 2
        inner[y0:y1, x0:x1] |= r2 <= 0.7
        outer[y0:y1, x0:x1] &= r2 > 4.0
    return inner, outer


def colour_counts(images: Sequence[LabelledImage]) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """(ball, background) colour counts over ``images`` (module doc)."""
    ball = np.zeros(BINS)
    background = np.zeros(BINS)
    for im in images:
        inner, outer = ellipse_masks(im.rgb.shape, im.boxes)
        ball += histogram(im.rgb, inner)
        background += histogram(im.rgb, outer)
    return ball, background


def _match(u: float, v: float, r: float, boxes: Sequence[Box]) -> tuple[int, Box | None]:
    """(1 positive / 0 negative / −1 ignore, the matched box) of a proposal (module doc)."""
    for box in boxes:
        cx, cy, bw, bh = box
        if abs(u - cx) <= bw / 2 and abs(v - cy) <= bh / 2:
            half = max(bw, bh) / 2.0
            return (1, box) if 1.0 / SCALE_RANGE <= r / half <= SCALE_RANGE else (-1, None)
    return 0, None


def _targets(u: float, v: float, r: float, box: Box) -> tuple[float, float, float]:
    cx, cy, bw, bh = box
    return (cx - u) / r, (cy - v) / r, math.log(max(bw, bh) / 2.0 / r)


def augment(window: npt.NDArray[np.uint8], rng: np.random.Generator, *, occlude: bool) -> npt.NDArray[np.uint8]:
    """One random photometric augmentation of an RGB window (module doc)."""
    import cv2

    out = window.astype(np.float32)
    out *= rng.uniform(0.55, 1.45)
    out *= rng.uniform(0.8, 1.2, size=3).astype(np.float32)
    img = np.clip(out, 0, 255).astype(np.uint8)
    if rng.random() < 0.4:
        img = np.asarray(cv2.GaussianBlur(img, (0, 0), rng.uniform(0.5, 1.6)), np.uint8)
    if occlude and rng.random() < 0.3:
        p = img.shape[0]
        side = int(p * rng.uniform(0.25, 0.45))
        x0 = int(rng.integers(0, p - side))
        y0 = int(rng.integers(p // 3, p - side))
        img = img.copy()
        img[y0 : y0 + side, x0 : x0 + side] = rng.integers(0, 90, size=3, dtype=np.uint8)
    if rng.random() < 0.5:
        ok, enc = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(25, 95))])
        if ok:
            img = np.asarray(cv2.imdecode(enc, cv2.IMREAD_UNCHANGED), np.uint8).reshape(img.shape)
    return img


def hard_negatives(
    images: Sequence[LabelledImage],
    score: Callable[[npt.NDArray[np.uint8], list[Proposal]], list[float]],
    table: ColourTable,
    *,
    ds: int,
    top: int,
    min_probability: float,
) -> list[list[Proposal]]:
    """Per image, the proposals outside every ball box that ``score`` (a trained verifier)
    gives at least ``min_probability``: the mistakes a second round trains against."""
    out: list[list[Proposal]] = []
    for im in images:
        props = [p for p in propose(table.scores(shrink(im.rgb, ds)), ds, top) if _match(p.u_px, p.v_px, p.radius_px, im.boxes)[0] == 0]
        probs = score(im.rgb, props) if props else []
        out.append([p for p, q in zip(props, probs, strict=True) if q >= min_probability])
    return out


def build(
    images: Sequence[LabelledImage],
    table: ColourTable,
    *,
    patch_px: int,
    context: float,
    ds: int,
    top: int,
    jitter: int,
    augment_p: float,
    seed: int,
    extra_negatives: Sequence[Sequence[Proposal]] = (),
    copies: int = 2,
) -> Samples:
    """Samples of ``images`` under ``table`` (module doc), seeded; ``extra_negatives`` (per
    image, e.g. :func:`hard_negatives`) join them ``copies`` times each."""
    rng = np.random.default_rng(seed)
    xs: list[npt.NDArray[np.float32]] = []
    ys: list[float] = []
    ts: list[tuple[float, float, float]] = []
    for k, im in enumerate(images):
        centres: list[tuple[float, float, float]] = []
        labels: list[float] = []
        targets: list[tuple[float, float, float]] = []
        for p in extra_negatives[k] if k < len(extra_negatives) else ():
            for _ in range(copies):
                centres.append((p.u_px, p.v_px, p.radius_px))
                labels.append(0.0)
                targets.append((0.0, 0.0, 0.0))
        for p in propose(table.scores(shrink(im.rgb, ds)), ds, top):
            kind, box = _match(p.u_px, p.v_px, p.radius_px, im.boxes)
            if kind < 0:
                continue
            centres.append((p.u_px, p.v_px, p.radius_px))
            labels.append(float(kind))
            targets.append(_targets(p.u_px, p.v_px, p.radius_px, box) if box is not None else (0.0, 0.0, 0.0))
        for box in im.boxes:
            half = max(box[2], box[3]) / 2.0
            for _ in range(jitter):
                r = half * math.exp(rng.uniform(-JITTER_SCALE, JITTER_SCALE))
                u = box[0] + rng.uniform(-JITTER_CENTRE, JITTER_CENTRE) * r
                v = box[1] + rng.uniform(-JITTER_CENTRE, JITTER_CENTRE) * r
                centres.append((u, v, r))
                t = _targets(u, v, r, box)
                tight = math.hypot(t[0], t[1]) <= POSITIVE_CENTRE and abs(t[2]) <= POSITIVE_SCALE
                labels.append(1.0 if tight else REGRESSION_ONLY)
                targets.append(t)
        if not centres:
            continue
        windows = extract(im.rgb, centres, patch_px, context)
        for i, label in enumerate(labels):
            if rng.random() < augment_p:
                windows[i] = augment(windows[i], rng, occlude=label != 0)
        xs.append(network_input(windows, table))
        ys.extend(labels)
        ts.extend(targets)
    if not xs:
        empty = np.zeros((0, 4, patch_px, patch_px), np.float32)
        return Samples(empty, np.zeros(0, np.float32), np.zeros((0, 3), np.float32))
    return Samples(np.concatenate(xs), np.asarray(ys, np.float32), np.asarray(ts, np.float32))
