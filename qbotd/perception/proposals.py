"""Stage 1 of the learned detector: cheap, high-recall ball proposals from the colour scores.

On the score image (``ColourTable.scores``, at 1/``ds`` resolution) in octaves of likelihood
ratio, clipped to [``FLOOR_OCTAVES``, ``CEIL_OCTAVES``], each scale ``r`` of ``SCALES_PX`` (radius
in the small image) gives a centre-surround response: the mean score in a (2r+1)² box minus the
mean in the ring out to (4r+1)² — high where a ball-sized patch of ball colour sits on other
colours.  Its local maxima (3×3) above ``MIN_RESPONSE`` are candidates (u, v, radius) in
full-resolution pixels, most responsive first; a candidate whose centre lies within another,
stronger one's radius at a similar scale (×2) is dropped (non-maximum suppression across
scales).  What the colour alone cannot tell apart (a yellow shirt, a poster, a lamp) is the
verifier's job: this stage only has to keep the ball among its first ``top`` proposals.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from qbotd.perception.color import SCORE_OFFSET, SCORE_PER_OCTAVE

SCALES_PX = (1.0, 1.5, 2.0, 3.0, 4.5, 6.5, 9.5, 14.0, 20.0)
FLOOR_OCTAVES = -3.0
CEIL_OCTAVES = 4.0
MIN_RESPONSE = 0.5
"""Octaves of centre-surround contrast a proposal needs (the ball's are 2–6)."""


@dataclass(frozen=True, slots=True)
class Proposal:
    """A place a ball may be: centre and radius in full-resolution pixels, and its response."""

    u_px: float
    v_px: float
    radius_px: float
    response: float


def octaves(scores: npt.NDArray[np.uint8]) -> npt.NDArray[np.float32]:
    """Score image → clipped log2 likelihood ratio (float32)."""
    out = (scores.astype(np.float32) - SCORE_OFFSET) * (1.0 / SCORE_PER_OCTAVE)
    return np.clip(out, FLOOR_OCTAVES, CEIL_OCTAVES, out=out)


def propose(scores: npt.NDArray[np.uint8], ds: int, top: int, *, min_radius_px: float = 0.0) -> list[Proposal]:
    """The ``top`` proposals (module doc) of a score image at 1/``ds`` resolution, strongest
    first; scales whose full-resolution radius is below ``min_radius_px`` are skipped."""
    import cv2

    llr = octaves(scores)
    h, w = llr.shape
    found: list[Proposal] = []
    for r in SCALES_PX:
        if r * ds < min_radius_px or 4 * r + 1 > min(h, w):
            continue
        inner_k, outer_k = 2 * round(r) + 1, 4 * round(r) + 1
        if r < 1.25:
            inner_k, outer_k = (1 if r < 0.75 else 3), 5
        inner = cv2.boxFilter(llr, cv2.CV_32F, (inner_k, inner_k), borderType=cv2.BORDER_REPLICATE)
        outer = cv2.boxFilter(llr, cv2.CV_32F, (outer_k, outer_k), borderType=cv2.BORDER_REPLICATE)
        a_in, a_out = float(inner_k * inner_k), float(outer_k * outer_k)
        ring = (outer * a_out - inner * a_in) * (1.0 / (a_out - a_in))
        response = inner - ring
        peaks = (response >= cv2.dilate(response, np.ones((3, 3), np.uint8))) & (response >= MIN_RESPONSE) & (inner > 0.0)
        vs, us = np.nonzero(peaks)
        if vs.size == 0:
            continue
        values = response[vs, us]
        if values.size > 4 * top:
            keep = np.argpartition(-values, 4 * top)[: 4 * top]
            vs, us, values = vs[keep], us[keep], values[keep]
        found.extend(
            Proposal((float(u) + 0.5) * ds - 0.5, (float(v) + 0.5) * ds - 0.5, r * ds, float(x))
            for u, v, x in zip(us.tolist(), vs.tolist(), values.tolist(), strict=True)
        )
    found.sort(key=lambda p: -p.response)
    kept: list[Proposal] = []
    for p in found:
        if any(
            (p.u_px - k.u_px) ** 2 + (p.v_px - k.v_px) ** 2 < max(k.radius_px, p.radius_px) ** 2
            and 0.5 <= p.radius_px / k.radius_px <= 2.0
            for k in kept
        ):
            continue
        kept.append(p)
        if len(kept) >= top:
            break
    return kept
