"""The straightforward detector the benchmark compares against (the seed's method, plainly coded).

Full-resolution numpy RGB thresholding, ``scipy.ndimage.label`` (8-connected), the largest blob's
centroid and the median depth of its pixels.  Same inputs and outputs as the pipeline's target
path; no obstacles, no refinement, no scoring.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from qbotd.perception.settings import VisionSettings

EIGHT = np.ones((3, 3), dtype=bool)


def baseline_detect(
    rgb: npt.NDArray[np.uint8], depth_mm: npt.NDArray[np.uint16], settings: VisionSettings
) -> tuple[float, float, float] | None:
    """(u, v, median depth in m or NaN) of the largest blob inside the RGB box, or None."""
    from scipy import ndimage

    lo = np.asarray(settings.rgb_lower, np.uint8)
    hi = np.asarray(settings.rgb_upper, np.uint8)
    mask = np.all((rgb >= lo) & (rgb <= hi), axis=2)
    labels, count = ndimage.label(mask, structure=EIGHT)
    if count == 0:
        return None
    sizes = np.bincount(labels.ravel())[1:]
    k = int(np.argmax(sizes)) + 1
    if sizes[k - 1] < settings.min_area_px:
        return None
    blob = labels == k
    v, u = ndimage.center_of_mass(blob)
    readings = depth_mm[blob]
    readings = readings[readings > 0]
    depth_m = float(np.median(readings)) / 1000.0 if readings.size else math.nan
    return float(u), float(v), depth_m
