"""The alternatives the seed names (§8): an edge/circle detector and background subtraction.

Both replace only the *proposal* stage of the pipeline; refinement, depth corroboration and the
observation are shared.  Each candidate carries the fraction of its pixels that pass the colour
model, so a circle or a moving blob of the wrong colour is rejected with a reason.

* ``hough`` — ``cv2.HoughCircles`` (gradient method) on the blurred grey image: finds round edges
  whatever the colour's brightness, so it survives light changes that break a colour threshold,
  but it needs a clear silhouette and a few pixels of radius.
* ``mog2`` — ``cv2.createBackgroundSubtractorMOG2``: the foreground of a *stationary* camera
  (recalibration mode, a robot waiting).  Useless on a moving camera or on unrelated stills: the
  first frames are all background.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from qbotd.perception import blobs
from qbotd.perception.blobs import Candidate
from qbotd.perception.settings import VisionSettings

if TYPE_CHECKING:
    from qbotd.perception.pipeline import VisionPipeline

MAX_CIRCLES = 16


class HoughProposer:
    """Circles from ``cv2.HoughCircles``, scored by their share of target colour."""

    def __init__(self, settings: VisionSettings) -> None:
        self._s = settings

    def __call__(self, p: VisionPipeline, small: npt.NDArray[np.uint8], ds: int) -> list[Candidate]:
        import cv2

        gray = cv2.GaussianBlur(cv2.cvtColor(small, cv2.COLOR_RGB2GRAY), (5, 5), 1.2)
        h, w = gray.shape
        min_r = max(2, int(math.sqrt(self._s.min_area_px / math.pi) / ds))
        circles = cv2.HoughCircles(
            gray, cv2.HOUGH_GRADIENT, dp=1, minDist=2 * min_r, param1=90, param2=16,
            minRadius=min_r, maxRadius=max(min_r + 1, min(h, w) // 3),
        )
        if circles is None:
            return []
        mask = p.color_mask(small)
        out = []
        for cx, cy, r in circles[0][:MAX_CIRCLES]:
            x0, x1 = max(0, int(cx - r)), min(w, int(cx + r) + 1)
            y0, y1 = max(0, int(cy - r)), min(h, int(cy + r) + 1)
            vv, uu = np.ogrid[y0:y1, x0:x1]
            disc = (uu - cx) ** 2 + (vv - cy) ** 2 <= r * r
            if not disc.any():
                continue
            fraction = float((mask[y0:y1, x0:x1][disc] > 0).mean())
            half = (ds - 1) / 2.0
            u, v, rf = float(cx) * ds + half, float(cy) * ds + half, float(r) * ds
            bbox = (int(u - rf), int(v - rf), max(1, int(2 * rf)), max(1, int(2 * rf)))
            cand = Candidate(u, v, math.pi * rf * rf * blobs.DISC_FILL / blobs.DISC_FILL, bbox, color_fraction=fraction)
            out.append(_replace_conf(cand, fraction * blobs.shape_confidence(cand, self._s.min_area_px)))
        return sorted(out, key=lambda c: -c.confidence)


class Mog2Proposer:
    """Foreground blobs of a MOG2 background model (the model learns from every frame it sees)."""

    def __init__(self, settings: VisionSettings) -> None:
        import cv2

        self._s = settings
        self._sub: Any = cv2.createBackgroundSubtractorMOG2(history=200, varThreshold=16.0, detectShadows=False)
        self._kernel = np.ones((3, 3), np.uint8)

    def __call__(self, p: VisionPipeline, small: npt.NDArray[np.uint8], ds: int) -> list[Candidate]:
        import cv2

        fg = self._sub.apply(small)
        fg = cv2.morphologyEx(fg, cv2.MORPH_OPEN, self._kernel)
        count, labels, stats, cents = cv2.connectedComponentsWithStats(fg, connectivity=self._s.connectivity)
        if count <= 1:
            return []
        color = p.color_mask(small) > 0
        hits = np.bincount(labels[color], minlength=count).astype(np.float64)
        areas = stats[:, cv2.CC_STAT_AREA].astype(np.float64)
        out = []
        half = (ds - 1) / 2.0
        for k in np.argsort(-areas[1:])[:12] + 1:
            if areas[k] * ds * ds < self._s.min_area_px:
                break
            x, y, w, h = (int(v) * ds for v in stats[k, :4])
            cand = Candidate(
                float(cents[k][0]) * ds + half, float(cents[k][1]) * ds + half, float(areas[k]) * ds * ds,
                (x, y, w, h), color_fraction=float(hits[k] / areas[k]),
            )
            out.append(_replace_conf(cand, blobs.shape_confidence(cand, self._s.min_area_px)))
        return sorted(out, key=lambda c: -c.confidence)


def _replace_conf(c: Candidate, confidence: float) -> Candidate:
    from dataclasses import replace

    return replace(c, confidence=confidence)
