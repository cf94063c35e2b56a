"""Stage 1 of the learned detector: cheap, high-recall ball proposals from the colour scores.

On the score image (``ColourTable.scores``, at 1/``ds`` resolution) in octaves of likelihood
ratio, clipped to [``FLOOR_OCTAVES``, ``CEIL_OCTAVES``], each scale ``r`` of ``SCALES_PX`` (radius
in the small image; the bigger ones on a ×2 and ×4 pyramid, ``LEVEL_SCALES``) gives a centre-surround response: the mean score in a (2r+1)² box minus the
mean in the ring out to (4r+1)² — high where a ball-sized patch of ball colour sits on other
colours.  Its local maxima (3×3) above ``MIN_RESPONSE`` are candidates (u, v, radius) in
full-resolution pixels, most responsive first; a candidate whose centre lies within another,
stronger one's radius at a similar scale (×2) is dropped (non-maximum suppression across
scales).  What the colour alone cannot tell apart (a yellow shirt, a poster, a lamp) is the
verifier's job: this stage only has to keep the ball among its first ``top`` proposals (plus
at most ``BIG_QUOTA`` from the coarsest levels).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from qbotd.perception.color import SCORE_OFFSET, SCORE_PER_OCTAVE

SCALES_PX = (1.0, 1.5, 2.0, 3.0, 4.5, 6.5, 9.5, 14.0, 20.0, 28.0, 40.0, 56.0, 80.0)
LEVEL_SCALES = ((1.0, 1.5, 2.0, 3.0), (2.25, 3.25), (2.375, 3.5, 5.0), (3.5, 5.0), (3.5, 5.0))
"""``SCALES_PX`` as computed: the first four on the score image, the next two on it shrunk ×2,
three shrunk ×4, two each shrunk ×8 and ×16 — up to 160 px radius at ``ds`` = 2, a ball half a
metre from the Kinect (a big ball needs no fine grid; the pyramid makes the search cost about
that of its finest level).  Where the ring would not fit the level it is narrowed to the
level's size."""
BIG_LEVEL = 3
BIG_QUOTA = 2
"""Levels from ``BIG_LEVEL`` on (×8, ×16: radii of 56–160 px at ``ds`` = 2) add at most
``BIG_QUOTA`` proposals beyond ``top``, and only when asked (``coarse``): the detector asks for
them when the frame has depth, whose size check can tell a ball half a metre away from a big
yellow wall — without depth nothing checks a region that size, and the verifier was trained on
the finer levels' windows only (the training stills have no depth)."""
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


def propose(
    scores: npt.NDArray[np.uint8], ds: int, top: int, *, min_radius_px: float = 0.0, coarse: bool = False
) -> list[Proposal]:
    """The ``top`` proposals (module doc) of a score image at 1/``ds`` resolution, strongest
    first; scales whose full-resolution radius is below ``min_radius_px`` are skipped.
    ``coarse``: also the levels from ``BIG_LEVEL`` on (at most ``BIG_QUOTA`` more)."""
    import cv2

    level = octaves(scores)
    found: list[Proposal] = []
    big: list[Proposal] = []
    for i, scales in enumerate(LEVEL_SCALES if coarse else LEVEL_SCALES[:BIG_LEVEL]):
        if i > 0:
            h, w = level.shape
            if min(h, w) < 12:
                break
            level = np.asarray(cv2.resize(level, (w // 2, h // 2), interpolation=cv2.INTER_AREA), np.float32)
        factor = ds << i
        for r in scales:
            if r * factor >= min_radius_px:
                (big if i >= BIG_LEVEL else found).extend(_peaks(level, r, factor, top))
    # The coarsest levels (a ball filling much of the frame) add at most ``BIG_QUOTA`` of their
    # own: their narrowed rings give big yellow regions strong responses that would otherwise
    # crowd the small far balls out.
    return sorted(_suppressed(found, top) + _suppressed(big, BIG_QUOTA), key=lambda p: -p.response)


def _suppressed(found: list[Proposal], top: int) -> list[Proposal]:
    """The ``top`` strongest of ``found`` after non-maximum suppression (module doc)."""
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


def _peaks(llr: npt.NDArray[np.float32], r: float, factor: int, top: int) -> list[Proposal]:
    """Centre-surround maxima at radius ``r`` of one pyramid level (``factor`` full-resolution
    pixels per pixel), at most ``4 · top`` of the strongest."""
    import cv2

    h, w = llr.shape
    inner_k, outer_k = 2 * round(r) + 1, 4 * round(r) + 1
    if r < 1.25:
        inner_k, outer_k = (1 if r < 0.75 else 3), 5
    fits = min(h, w) - (1 - min(h, w) % 2)  # the largest odd size inside the level
    outer_k = min(outer_k, fits)
    if outer_k < inner_k + 2:
        return []
    inner = cv2.boxFilter(llr, cv2.CV_32F, (inner_k, inner_k), borderType=cv2.BORDER_REPLICATE)
    outer = cv2.boxFilter(llr, cv2.CV_32F, (outer_k, outer_k), borderType=cv2.BORDER_REPLICATE)
    a_in, a_out = float(inner_k * inner_k), float(outer_k * outer_k)
    # inner − ring mean, the ring being the outer box without the inner one
    response = cv2.addWeighted(inner, 1.0 + a_in / (a_out - a_in), outer, -a_out / (a_out - a_in), 0.0)
    peaks = cv2.compare(response, cv2.dilate(response, np.ones((3, 3), np.uint8)), cv2.CMP_GE)
    peaks = cv2.bitwise_and(peaks, cv2.threshold(response, MIN_RESPONSE, 255, cv2.THRESH_BINARY)[1].astype(np.uint8))
    peaks = cv2.bitwise_and(peaks, cv2.threshold(inner, 0.0, 255, cv2.THRESH_BINARY)[1].astype(np.uint8))
    where = cv2.findNonZero(peaks)
    if where is None:
        return []
    xy = np.asarray(where, np.intp).reshape(-1, 2)
    us, vs = xy[:, 0], xy[:, 1]
    values = np.asarray(response, np.float32)[vs, us]
    if values.size > 4 * top:
        keep = np.argpartition(-values, 4 * top)[: 4 * top]
        us, vs, values = us[keep], vs[keep], values[keep]
    return [
        Proposal((float(u) + 0.5) * factor - 0.5, (float(v) + 0.5) * factor - 0.5, r * factor, float(x))
        for u, v, x in zip(us.tolist(), vs.tolist(), values.tolist(), strict=True)
    ]
