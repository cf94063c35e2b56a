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

DISC_FILL = math.pi / 4.0


@dataclass(frozen=True, slots=True)
class Candidate:
    """One blob that might be the target, in full-resolution pixels."""

    u_px: float
    v_px: float
    area_px: float
    bbox: tuple[int, int, int, int]
    """x, y, width, height."""
    color_fraction: float = 1.0
    """Fraction of the blob's pixels of target colour (1 for colour-mask blobs)."""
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

    @property
    def fill(self) -> float:
        return self.area_px / max(1.0, float(self.bbox[2] * self.bbox[3]))

    @property
    def aspect(self) -> float:
        w, h = self.bbox[2], self.bbox[3]
        return min(w, h) / max(1, w, h)

    @property
    def radius_px(self) -> float:
        """Apparent radius: the larger of the area's equivalent radius and half the long side (a
        partly hidden ball keeps its full width)."""
        return max(math.sqrt(self.area_px / math.pi), 0.5 * max(self.bbox[2], self.bbox[3]))


def components(
    mask: npt.NDArray[np.uint8], connectivity: int, min_area_px: float, scale: int, limit: int = 12
) -> list[Candidate]:
    """Blobs of ``mask`` (computed at 1/``scale`` resolution) with full-resolution area ≥
    ``min_area_px``, largest first, at most ``limit`` of them."""
    import cv2

    count, _labels, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=connectivity)
    if count <= 1:
        return []
    areas = stats[1:, cv2.CC_STAT_AREA].astype(np.float64) * (scale * scale)
    order = np.argsort(-areas)[:limit]
    out = []
    half = (scale - 1) / 2.0
    for i in order:
        if areas[i] < min_area_px:
            break
        x, y, w, h = (int(v) * scale for v in stats[i + 1, :4])
        u, v = centroids[i + 1]
        out.append(Candidate(u * scale + half, v * scale + half, float(areas[i]), (x, y, w, h)))
    return out


def shape_reason(c: Candidate) -> str:
    """Why a blob cannot be a ball from its shape alone ("" if it can)."""
    if c.aspect < 0.3:
        return f"elongated blob ({c.bbox[2]}×{c.bbox[3]} px)"
    if c.fill > 0.93 and c.area_px >= 150:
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
    return fill_term * math.sqrt(c.aspect) * size_term * c.color_fraction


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


def with_score(c: Candidate, confidence: float, reason: str = "") -> Candidate:
    """``c`` with its confidence, ranking score (confidence, mildly favouring size) and reason."""
    score = confidence * math.sqrt(c.area_px)
    return replace(c, confidence=confidence, score=score, reason=reason)
