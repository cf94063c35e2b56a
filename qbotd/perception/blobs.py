"""Blob detection and candidate scoring.

Connected components of the colour mask (4- or 8-connected, OpenCV's
``connectedComponentsWithStats``) become candidates.  Two ways to pick the target:

* ``largest`` — the seed's method: the biggest blob of at least ``min_area_px`` wins.
* ``scored`` (default) — each blob is scored by how much it looks like a ball:
  *fill* (area / bounding-box area; a disc fills π/4 ≈ 0.785 — and so does a half-hidden disc —
  while a poster or shirt fills ≈ 1), *aspect* (short / long side of the box), *size* (tiny specks
  are less sure) and, when depth is present, *depth agreement* (apparent radius vs. the radius a
  sphere of the known diameter has at the measured range).  Blobs that are clearly not a ball are
  rejected with a reason; the best remaining blob wins if its confidence reaches
  ``min_confidence``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

from qbotd.perception.color import SCORE_PER_OCTAVE

DISC_FILL = math.pi / 4.0
RECTANGLE_FILL = 0.88
RECTANGLE_FILL_PER_PX = 0.3
"""Above ``RECTANGLE_FILL + RECTANGLE_FILL_PER_PX / radius_px`` a blob fills its box like a
rectangle (a poster, a shirt: 0.92–1).  A sharp disc fills π/4 at any size; a blurred and
thresholded one fills more the smaller it is (measured on rendered discs blurred by σ = 0.3 r:
0.80 at r = 50 px, 0.83 at 10, 0.88 at 5), so a small ball gets the margin — its radius counted
in pixels of the grid the fill was measured on (``Candidate.grid_px``): at 1/2 scale a 20 px
ball is a 10 px disc, and fills its box as one (91 % for a clean 45 px ball in the RoboCup
frames, 0.74–0.92 for drawn 8–12 px discs depending on where they fall on the grid)."""


def rectangle_fill(radius_px: float) -> float:
    """The fill above which a blob of this apparent radius counts as a rectangle."""
    return RECTANGLE_FILL + RECTANGLE_FILL_PER_PX / max(radius_px, 1.0)


@dataclass(frozen=True, slots=True)
class Candidate:
    """One blob that might be the target, in full-resolution pixels."""

    u_px: float
    v_px: float
    area_px: float
    bbox: tuple[int, int, int, int]
    """x, y, width, height."""
    hull_area_px: float = math.nan
    """Pixels inside the blob's convex hull (NaN = not measured): a ball broken up by highlights,
    shadows or a thin occluder keeps the round hull of the whole ball."""
    color_fraction: float = 1.0
    """Fraction of the blob's pixels of target colour (1 for colour-mask blobs)."""
    at_border: bool = False
    """The box touches the image border: the blob may be cut, so its aspect says little."""
    depth_m: float = math.nan
    """Median depth (optical z) of the blob's pixels with a reading."""
    range_m: float = math.nan
    expected_radius_px: float = math.nan
    confidence: float = 0.0
    score: float = 0.0
    reason: str = ""
    """Empty for an acceptable candidate, else why it was rejected."""
    component: npt.NDArray[np.uint8] | None = field(default=None, compare=False, repr=False)
    """Full-resolution mask (255 = blob) of the bounding box, for the overlay outline."""
    grid_px: int = 1
    """Full-resolution pixels per pixel of the grid the blob's shape (box, hull) was measured on:
    the ``downscale`` for a coarse blob, 1 once refined at full resolution."""

    @property
    def fill(self) -> float:
        """Share of the bounding box inside the outline (convex hull): π/4 for a disc."""
        inside = self.hull_area_px if math.isfinite(self.hull_area_px) else self.area_px
        return min(1.0, inside / max(1.0, float(self.bbox[2] * self.bbox[3])))

    @property
    def density(self) -> float:
        """Share of the hull that is target colour (1 = solid)."""
        if not math.isfinite(self.hull_area_px) or self.hull_area_px <= 0:
            return 1.0
        return min(1.0, self.area_px / self.hull_area_px)

    @property
    def aspect(self) -> float:
        """Short over long side of the box (at least 0.5 for a blob cut by the image border)."""
        w, h = self.bbox[2], self.bbox[3]
        ratio = min(w, h) / max(1, w, h)
        return max(ratio, 0.5) if self.at_border else ratio

    @property
    def radius_px(self) -> float:
        """Apparent radius: the larger of the area's equivalent radius and half the long side (a
        partly hidden ball keeps its full width)."""
        return max(math.sqrt(self.area_px / math.pi), 0.5 * max(self.bbox[2], self.bbox[3]))


def components(
    mask: npt.NDArray[np.uint8],
    connectivity: int,
    min_area_px: float,
    scale: int,
    limit: int = 12,
    strong: npt.NDArray[np.bool_] | None = None,
) -> list[Candidate]:
    """Blobs of ``mask`` (computed at 1/``scale`` resolution) with full-resolution area ≥
    ``min_area_px``, largest first, at most ``limit`` of them; with ``strong``, only blobs that
    contain a strong pixel."""
    import cv2

    if strong is None and connectivity == 8:
        return _contour_components(mask, min_area_px, scale, limit)
    count, labels, stats, centroids = cv2.connectedComponentsWithStatsWithAlgorithm(
        mask, connectivity, cv2.CV_32S, cv2.CCL_BBDT
    )
    if count <= 1:
        return []
    areas = stats[1:, cv2.CC_STAT_AREA].astype(np.float64) * (scale * scale)
    if strong is not None:  # hysteresis: a blob needs at least one strong pixel
        seeded = np.bincount(labels[strong], minlength=count)[1:] > 0
        areas = np.where(seeded, areas, 0.0)
    order = np.argsort(-areas)[:limit]
    out = []
    half = (scale - 1) / 2.0
    for i in order:
        if areas[i] < min_area_px or areas[i] == 0.0:
            break
        sx, sy, sw, sh = (int(v) for v in stats[i + 1, :4])
        hull = hull_area(labels[sy : sy + sh, sx : sx + sw] == i + 1) * (scale * scale)
        u, v = centroids[i + 1]
        bbox = (sx * scale, sy * scale, sw * scale, sh * scale)
        out.append(Candidate(u * scale + half, v * scale + half, float(areas[i]), bbox, hull_area_px=hull, grid_px=scale))
    return out


def _contour_components(mask: npt.NDArray[np.uint8], min_area_px: float, scale: int, limit: int) -> list[Candidate]:
    """``components`` for 8-connectivity via outer contours (far cheaper than labelling with
    statistics): each outer contour is one 8-connected blob; its pixels are the filled contour
    AND the mask, so holes stay holes."""
    import cv2

    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    s2 = scale * scale
    boxes = [(cv2.boundingRect(k), k) for k in contours]
    boxes = [b for b in boxes if b[0][2] * b[0][3] * s2 >= min_area_px]  # area ≤ box area
    boxes.sort(key=lambda b: -b[0][2] * b[0][3])
    found = []
    half = (scale - 1) / 2.0
    for (x, y, w, h), outline in boxes[: 2 * limit]:
        blob = np.zeros((h, w), np.uint8)
        cv2.drawContours(blob, [outline], -1, 255, -1, offset=(-x, -y))
        blob = np.asarray(cv2.bitwise_and(blob, mask[y : y + h, x : x + w]), np.uint8)
        m = cv2.moments(blob, binaryImage=True)
        area = float(m["m00"]) * s2
        if area < min_area_px:
            continue
        hull = cv2.convexHull(outline)
        hull_px = float(cv2.contourArea(hull) + 0.5 * cv2.arcLength(hull, True) + 1.0) * s2
        u = (m["m10"] / m["m00"] + x) * scale + half
        v = (m["m01"] / m["m00"] + y) * scale + half
        found.append(Candidate(u, v, area, (x * scale, y * scale, w * scale, h * scale), hull_area_px=hull_px, grid_px=scale))
    found.sort(key=lambda c: -c.area_px)
    return found[:limit]


def hull_area(blob: npt.NDArray[np.bool_] | npt.NDArray[np.uint8]) -> float:
    """Pixel count of the convex hull of a binary crop."""
    return hull_geometry(blob)[0]


def hull_geometry(blob: npt.NDArray[np.bool_] | npt.NDArray[np.uint8]) -> tuple[float, float, float]:
    """(pixel count, centroid u, centroid v) of the convex hull of a binary crop.  The count is
    the polygon's area through pixel centres plus half its perimeter plus one (exact for
    axis-aligned rectangles, close for discs)."""
    import cv2

    contours, _ = cv2.findContours(blob.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return 0.0, math.nan, math.nan
    hull = cv2.convexHull(np.concatenate(contours))
    m = cv2.moments(hull)
    if m["m00"] > 0:
        u, v = m["m10"] / m["m00"], m["m01"] / m["m00"]
    else:
        u, v = float(hull[:, 0, 0].mean()), float(hull[:, 0, 1].mean())
    return float(cv2.contourArea(hull) + 0.5 * cv2.arcLength(hull, True) + 1.0), u, v


def shape_reason(c: Candidate, *, cut_by_border: bool = False) -> str:
    """Why a blob cannot be a ball from its shape alone ("" if it can).  ``cut_by_border``: the
    blob touches the image border and depth confirmed its size, so a box-like outline (a disc
    cut by the frame edge) is allowed."""
    if c.aspect < 0.3:
        return f"elongated blob ({c.bbox[2]}×{c.bbox[3]} px)"
    if c.fill > rectangle_fill(c.radius_px / c.grid_px) and c.area_px >= 150 and not cut_by_border:
        return f"not round: fills {c.fill:.0%} of its box (a rectangle, not a ball)"
    if c.fill < 0.2:
        return f"not round: fills only {c.fill:.0%} of its box"
    return ""


def color_reason(c: Candidate) -> str:
    """Why a non-colour proposal (circle, moving blob) cannot be the target ("" if it can)."""
    if c.color_fraction < 0.25:
        return f"only {c.color_fraction:.0%} of its pixels are target colour"
    return ""


def shape_confidence(c: Candidate, min_area_px: float) -> float:
    """0–1 from fill, aspect and size (see module doc)."""
    fill_term = math.exp(-(((c.fill - DISC_FILL) / 0.25) ** 2))
    size_term = 1.0 - math.exp(-c.area_px / min_area_px)
    return fill_term * math.sqrt(c.aspect) * size_term * c.color_fraction * math.sqrt(c.density)


def depth_agreement(radius_px: float, expected_radius_px: float, tolerance: float) -> tuple[float, str]:
    """(0–1 agreement, rejection reason or "") of an apparent radius with the expected one."""
    ratio = radius_px / expected_radius_px
    if ratio > 1.0 + tolerance or ratio < 1.0 - 1.5 * tolerance:
        return 0.0, (
            f"size does not match depth: radius {radius_px:.1f} px, the target would be "
            f"{expected_radius_px:.1f} px at that range"
        )
    return math.exp(-(math.log(ratio) ** 2) / (2 * 0.3**2)), ""


def rank(candidates: list[Candidate], method: str) -> Candidate | None:
    """The winner: the largest blob (``largest``), else the best-scoring acceptable one; None if
    every candidate was rejected (then the caller reports the best rejected one's reason)."""
    if not candidates:
        return None
    if method == "largest":
        ok = [c for c in candidates if not c.reason]
        return max(ok, key=lambda c: c.area_px) if ok else None
    ok = [c for c in candidates if not c.reason]
    return max(ok, key=lambda c: c.score) if ok else None


def with_score(
    c: Candidate,
    confidence: float,
    reason: str = "",
    *,
    depth_m: float = math.nan,
    range_m: float = math.nan,
    expected_radius_px: float = math.nan,
) -> Candidate:
    """``c`` with its confidence, ranking score (confidence × √area: of equally ball-like blobs
    the bigger is surer), reason and depth results, in one copy."""
    score = confidence * math.sqrt(c.area_px)
    return replace(
        c,
        confidence=confidence,
        score=score,
        reason=reason,
        depth_m=depth_m,
        range_m=range_m,
        expected_radius_px=expected_radius_px,
    )


EVIDENCE_SIGMA_PX = (1.5, 4.0)
"""Centre and surround of the evidence detector's difference of Gaussians, full-resolution px:
tuned to the balls the colour threshold loses (3–8 px radius: a blob of radius r responds most
at σ ≈ r/√2); bigger balls reach the colour threshold's minimum area anyway."""
EVIDENCE_PEAK_WINDOW = 7
"""A peak is the maximum of its 7 × 7 neighbourhood (≈ 2 σ of the surround)."""
EVIDENCE_MIN_ASPECT = 0.5
"""A peak's blob must be at least half as tall as wide (or the reverse): blurred by the centre
Gaussian, even a half-hidden small ball gives a roundish blob, a line or an edge a flat one."""
EVIDENCE_REGION = 0.5
"""A peak's blob: the pixels connected to it with at least half its contrast."""


def evidence_contrast(scores: npt.NDArray[np.uint8]) -> npt.NDArray[np.int16]:
    """Centre-surround contrast (difference of Gaussians, ``EVIDENCE_SIGMA_PX``) of a colour
    evidence image (uint8 scores, ``color.SCORE_PER_OCTAVE`` per octave): high where a small patch is
    more ball-coloured than its surroundings, whether or not any of its pixels reaches the
    colour threshold.  In score units (int16: 1/16 octave is finer than any threshold).  The
    blurs are separable filters straight to int16 (half the time of ``GaussianBlur`` on uint8
    here), with kernels of ±3 σ as ``GaussianBlur`` uses for 8-bit images."""
    import cv2

    centre, surround = (_gaussian_16s(scores, sigma) for sigma in EVIDENCE_SIGMA_PX)
    return np.asarray(cv2.subtract(centre, surround), np.int16)


def _gaussian_16s(image: npt.NDArray[np.uint8], sigma_px: float) -> npt.NDArray[np.int16]:
    import cv2

    kernel = cv2.getGaussianKernel(round(6 * sigma_px + 1) | 1, sigma_px)
    return np.asarray(cv2.sepFilter2D(image, cv2.CV_16S, kernel, kernel, borderType=cv2.BORDER_REFLECT_101), np.int16)


def evidence_peaks(
    contrast: npt.NDArray[np.int16], min_contrast: float, limit: int
) -> list[tuple[int, int, float]]:
    """(x, y, contrast in octaves) of the strongest local maxima of at least ``min_contrast``
    octaves, best first.
    Peaks within two surround σ of the image border are ignored: there the surround is
    mirrored image, not the ball's surroundings (and a ball cut by the border is no small ball)."""
    import cv2

    edge = int(2 * EVIDENCE_SIGMA_PX[1])
    h, w = contrast.shape
    if h <= 2 * edge or w <= 2 * edge:
        return []
    inner = contrast[edge : h - edge, edge : w - edge]
    floor = math.ceil(min_contrast * SCORE_PER_OCTAVE)  # the contrast is integer
    strong = (inner >= floor).view(np.uint8)
    if not cv2.countNonZero(strong):
        return []
    top = cv2.dilate(contrast, np.ones((EVIDENCE_PEAK_WINDOW, EVIDENCE_PEAK_WINDOW), np.uint8))
    keep = cv2.bitwise_and(strong, cv2.compare(inner, top[edge : h - edge, edge : w - edge], cv2.CMP_GE))
    points = cv2.findNonZero(keep)
    if points is None:
        return []
    points = np.asarray(points, np.intp).reshape(-1, 2)
    xs, ys = points[:, 0] + edge, points[:, 1] + edge
    values = contrast[ys, xs]
    order = np.argsort(-values, kind="stable")[:limit]
    return [(int(xs[i]), int(ys[i]), float(values[i]) / SCORE_PER_OCTAVE) for i in order]


def evidence_candidates(
    contrast: npt.NDArray[np.int16], min_contrast: float, limit: int = 4
) -> list[tuple[Candidate, float]]:
    """Candidates from the peaks of ``evidence_contrast``: each peak's blob (the pixels
    connected to it with ≥ ``EVIDENCE_REGION`` of its contrast, within 3 surround σ) with its
    contrast-weighted centroid, so the usual shape, field and depth checks judge it; each with
    its peak's contrast (octaves)."""
    import cv2

    h_img, w_img = contrast.shape
    reach = int(3 * EVIDENCE_SIGMA_PX[1])
    out = []
    for x, y, value in evidence_peaks(contrast, min_contrast, limit):
        x0, y0 = max(0, x - reach), max(0, y - reach)
        win = contrast[y0 : min(h_img, y + reach + 1), x0 : min(w_img, x + reach + 1)]
        region = np.asarray(win >= EVIDENCE_REGION * value * SCORE_PER_OCTAVE, np.uint8)
        _, labels = cv2.connectedComponents(region, connectivity=8)
        own = labels == labels[y - y0, x - x0]
        ys, xs = np.nonzero(own)
        bx, by = int(xs.min()), int(ys.min())
        bw, bh = int(xs.max()) - bx + 1, int(ys.max()) - by + 1
        comp = np.where(own[by : by + bh, bx : bx + bw], 255, 0).astype(np.uint8)
        weights = np.where(own, win, 0).astype(np.float32)
        m = cv2.moments(weights)
        u, v = m["m10"] / m["m00"] + x0, m["m01"] / m["m00"] + y0
        box = (bx + x0, by + y0, bw, bh)
        out.append((Candidate(u, v, float(ys.size), box, hull_area_px=hull_area(comp), component=comp), value))
    return out
