"""The learned detector's colour likelihood: P(colour | ball) / P(colour | background).

A :class:`ColourTable` holds two normalised colour histograms over RGB quantised to
``TABLE_BITS`` bits per channel (32 levels, 32 768 bins): the ball's and the background's.  The
shipped model carries the ones learned across every training session (the *generic* table);
the 5-frame calibration (``qbotd vision calibrate``, the daemon's recalibration mode) adds a
venue's own histograms (``ColorCalibration.target_counts`` / ``background_counts``), and
:meth:`ColourTable.adapted` mixes them in: ball ``(1 − a)·generic + a·venue``, background
``(1 − b)·generic + b·venue`` (``VENUE_BALL_SHARE``, ``VENUE_BACKGROUND_SHARE``): five frames
show a venue's background well and its ball in a few poses only.

:meth:`ColourTable.scores` is the per-pixel log-likelihood ratio as uint8,
``SCORE_OFFSET + SCORE_PER_OCTAVE``·log2(ratio) (the encoding ``color`` uses), one
``cv2.calcBackProject`` look-up per pixel.  Both the proposal stage and the verifier's fourth
input channel read it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from qbotd.perception.color import SCORE_OFFSET, SCORE_PER_OCTAVE

TABLE_BITS = 5
LEVELS = 1 << TABLE_BITS
BINS = LEVELS**3
SMOOTH_SIGMA = 1.0
"""Gaussian smoothing of each histogram, in bins (colours between the samples' are not holes)."""
VENUE_BALL_SHARE = 0.5
VENUE_BACKGROUND_SHARE = 0.7
EPS = 1e-7


def quantise(rgb: npt.NDArray[np.uint8]) -> npt.NDArray[np.intp]:
    """Flat bin index (r, g, b major to minor) of each pixel of an RGB uint8 array (…×3)."""
    shift = 8 - TABLE_BITS
    q = (rgb >> shift).astype(np.intp)
    return (q[..., 0] << (2 * TABLE_BITS)) | (q[..., 1] << TABLE_BITS) | q[..., 2]


def histogram(rgb: npt.NDArray[np.uint8], mask: npt.NDArray[np.bool_] | None = None) -> npt.NDArray[np.float64]:
    """Pixel counts per bin of ``rgb`` (only where ``mask``)."""
    index = quantise(rgb)
    picked = index[mask] if mask is not None else index.ravel()
    return np.bincount(picked, minlength=BINS).astype(np.float64)


def resample_counts(counts: npt.NDArray[np.float64], bits: int) -> npt.NDArray[np.float64]:
    """Counts over ``bits`` bits per channel re-binned to ``TABLE_BITS`` (a coarser bin's count
    spread evenly over the finer bins it covers; a finer one's summed)."""
    levels = 1 << bits
    cube = counts.reshape(levels, levels, levels)
    if bits < TABLE_BITS:
        k = 1 << (TABLE_BITS - bits)
        cube = np.repeat(np.repeat(np.repeat(cube, k, 0), k, 1), k, 2) / float(k**3)
    elif bits > TABLE_BITS:
        k = 1 << (bits - TABLE_BITS)
        cube = cube.reshape(LEVELS, k, LEVELS, k, LEVELS, k).sum(axis=(1, 3, 5))
    return np.ascontiguousarray(cube).ravel()


def _normalised_smooth(counts: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    from scipy import ndimage

    cube = ndimage.gaussian_filter(counts.reshape(LEVELS, LEVELS, LEVELS), SMOOTH_SIGMA, mode="nearest")
    total = float(cube.sum())
    out: npt.NDArray[np.float64] = (cube / total if total > 0 else np.full_like(cube, 1.0 / BINS)).ravel()
    return out


class ColourTable:
    """Ball and background colour distributions and the score table they give (module doc)."""

    def __init__(self, ball: npt.NDArray[np.float64], background: npt.NDArray[np.float64]) -> None:
        if ball.shape != (BINS,) or background.shape != (BINS,):
            raise ValueError(f"colour histograms must have {BINS} bins, got {ball.shape} and {background.shape}")
        self.ball = ball
        self.background = background
        ratio = (ball + EPS) / (background + EPS)
        self.table: npt.NDArray[np.uint8] = np.clip(
            np.rint(SCORE_OFFSET + SCORE_PER_OCTAVE * np.log2(ratio)), 0, 255
        ).astype(np.uint8)
        self._hist: Any = None

    @classmethod
    def from_counts(cls, ball: npt.NDArray[np.float64], background: npt.NDArray[np.float64]) -> ColourTable:
        """From raw pixel counts (smoothed and normalised here)."""
        return cls(_normalised_smooth(ball), _normalised_smooth(background))

    def adapted(self, ball_counts: npt.NDArray[np.float64], background_counts: npt.NDArray[np.float64], bits: int) -> ColourTable:
        """This table with a venue's colour counts (``bits`` per channel) mixed in (module doc)."""
        ball = _normalised_smooth(resample_counts(ball_counts, bits))
        background = _normalised_smooth(resample_counts(background_counts, bits))
        a, b = VENUE_BALL_SHARE, VENUE_BACKGROUND_SHARE
        return ColourTable((1 - a) * self.ball + a * ball, (1 - b) * self.background + b * background)

    def scores(self, rgb: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
        """Per-pixel score (module doc) of an RGB uint8 image, same height and width."""
        import cv2

        if self._hist is None:
            # A plain 3-D numpy array reaches calcBackProject as a 2-D Mat with many channels;
            # wrap it as a true 3-D Mat (as ``color.ColorModel`` does).
            cube = self.table.reshape(LEVELS, LEVELS, LEVELS).astype(np.float32)
            self._hist = cv2.Mat(cube, wrap_channels=False)  # type: ignore[no-untyped-call]
        out = cv2.calcBackProject([np.ascontiguousarray(rgb)], [0, 1, 2], self._hist, [0, 256, 0, 256, 0, 256], 1)
        return np.asarray(out, dtype=np.uint8)
