"""Debug overlay: what the detector saw, drawn on a copy of the RGB frame.

As in the seed (§5.1): a 3×3 square of pure red pixels (255, 0, 0) centred on the target centroid.
Beyond it: the winning blob's outline in green, rejected candidates' boxes in grey, and one line of
text (range/confidence, or why nothing was detected).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from qbotd.perception.pipeline import Detection

RED = (255, 0, 0)
GREEN = (0, 220, 0)
GREY = (160, 160, 160)
WHITE = (255, 255, 255)


def draw_overlay(rgb: npt.NDArray[np.uint8], det: Detection) -> npt.NDArray[np.uint8]:
    """A new RGB image with the overlay; ``rgb`` is not modified."""
    import cv2

    out = np.ascontiguousarray(rgb.copy())
    for c in det.candidates:
        if c is not det.best and c.reason:
            x, y, w, h = c.bbox
            cv2.rectangle(out, (x, y), (x + w - 1, y + h - 1), GREY, 1)
    target = det.perception.target
    best = det.best
    if best is not None and target.detected:
        x, y, w, h = best.bbox
        if best.component is not None and best.component.shape == (h, w):
            contours, _ = cv2.findContours(best.component, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            cv2.drawContours(out, contours, -1, GREEN, 1, offset=(x, y))
        else:
            cv2.circle(out, (round(best.u_px), round(best.v_px)), max(1, round(best.radius_px)), GREEN, 1)
        rng = f"{target.range_m:.2f} m" if math.isfinite(target.range_m) else "no depth"
        text = f"target {rng} conf {target.confidence:.2f}"
    else:
        text = target.reason or "no target"
    cv2.putText(out, text[:70], (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, WHITE, 1, cv2.LINE_AA)
    if target.detected:
        u, v = round(target.u_px), round(target.v_px)
        h_img, w_img = out.shape[:2]
        out[max(0, v - 1) : min(h_img, v + 2), max(0, u - 1) : min(w_img, u + 2)] = RED
    return out
