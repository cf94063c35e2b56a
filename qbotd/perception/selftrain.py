"""Self-training: recent confirmed detections mixed into the learned colour model.

The issue's recalibration names it ("learning the target's colour distribution from recent
confirmed detections"); ``[vision] self_training`` switches it (on by default: docs/vision.md
has the measurements).  A learned calibration keeps the colour histograms its table came from
(``ColorCalibration.target_counts`` / ``background_counts``).  After a *confirmed* detection —
found by the coarse search (not the full-resolution fallback), confidence ≥
``FOLD_MIN_CONFIDENCE``, apparent radius ≥ ``FOLD_MIN_RADIUS_PX``, not cut by the image border —
the ball's inner ellipse joins an online ball histogram and everything outside twice its radius
an online background histogram (the calibration's own sampling, ``calibration._counts``).  The
table is then rebuilt from the mixture ``(1 − a)·calibration + a·online`` of each (normalised)
histogram, with ``a = weight · n / (n + FOLD_HALF_COUNT)`` after ``n`` folds, so the online part
never outweighs ``weight`` (``[vision] self_training_weight``) and a single fold counts little.
The thresholds and the context rules stay those of the calibration.

Causal and bounded: only past frames change later ones, at most one fold per
``FOLD_INTERVAL_S`` of frame time (a 30 Hz camera sees the same scene thirty times a second;
the rebuild costs a few milliseconds), and the state is dropped whenever a calibration is
applied.  A calibration without the histograms (files written before them, HSV or RGB boxes)
is never changed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import msgspec
import numpy as np
import numpy.typing as npt

from qbotd.perception.blobs import Candidate
from qbotd.perception.calibration import ColorCalibration, counts_of, decode_counts, score_table
from qbotd.perception.color import encode_lut

FOLD_MIN_CONFIDENCE = 0.4
FOLD_MIN_RADIUS_PX = 6.0
"""A detection is folded in only if it is this sure and this big (a few pixels of a small ball
are mostly its blurred rim: the carpet's colour, not the ball's)."""
FOLD_HALF_COUNT = 5.0
"""After this many folds the online histograms have half their final weight."""
FOLD_INTERVAL_S = 1.0
"""At most one fold per this much frame time."""


@dataclass(slots=True)
class _Histograms:
    """The calibration's colour histograms and the online ones folded in so far (pixel counts)."""

    target: npt.NDArray[np.float64]
    background: npt.NDArray[np.float64]
    online_target: npt.NDArray[np.float64]
    online_background: npt.NDArray[np.float64]


class SelfTraining:
    """The online histograms of one pipeline's current calibration (see module doc)."""

    def __init__(self, calibration: ColorCalibration, weight: float) -> None:
        self.calibration = calibration
        self.weight = weight
        self.folds = 0
        self._last_stamp_s = -math.inf
        self._hist: _Histograms | None = None
        cal = calibration
        if cal.color_space == "learned" and cal.target_counts and cal.background_counts and weight > 0:
            target = decode_counts(cal.target_counts, cal.lut_bits)
            background = decode_counts(cal.background_counts, cal.lut_bits)
            self._hist = _Histograms(target, background, np.zeros_like(target), np.zeros_like(background))

    @property
    def active(self) -> bool:
        """Whether the calibration can be self-trained (a learned table with its histograms)."""
        return self._hist is not None

    def wants(self, best: Candidate, stamp_s: float) -> bool:
        """Whether :meth:`fold` would take this detection (cheap: the gates of the module doc)."""
        return (
            self._hist is not None
            and best.confidence >= FOLD_MIN_CONFIDENCE
            and best.radius_px >= FOLD_MIN_RADIUS_PX
            and not best.at_border
            and stamp_s - self._last_stamp_s >= FOLD_INTERVAL_S
        )

    def fold(self, rgb: npt.NDArray[np.uint8], best: Candidate, stamp_s: float) -> ColorCalibration | None:
        """Fold a coarse-search detection ``best`` of the frame ``rgb`` in; the rebuilt
        calibration, or None if it was not folded (gates in the module doc)."""
        h = self._hist
        if h is None or not self.wants(best, stamp_s):
            return None
        self._last_stamp_s = stamp_s
        d = 2.0 * best.radius_px
        target, background = counts_of(rgb, (best.u_px, best.v_px, d, d), self.calibration.lut_bits)
        h.online_target += target
        h.online_background += background
        self.folds += 1
        a = self.weight * self.folds / (self.folds + FOLD_HALF_COUNT)
        mixed_target = (1.0 - a) * _normalised(h.target) + a * _normalised(h.online_target)
        mixed_background = (1.0 - a) * _normalised(h.background) + a * _normalised(h.online_background)
        scores = score_table(mixed_target, mixed_background, self.calibration.lut_bits)
        return msgspec.structs.replace(self.calibration, lut=encode_lut(scores))


def _normalised(counts: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    return counts / max(float(counts.sum()), 1e-12)
