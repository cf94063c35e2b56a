"""Kinect v1 raw 11-bit disparity ↔ millimetres (first-order model from OpenKinect).

``z [m] = 1 / (raw·(−0.0030711016) + 3.3309495161)``, valid for raw below ≈ 1084 (beyond that the
denominator reaches zero); 2047 means "no reading".  The one disparity model of qbotd: the QBot2
driver uses it when libfreenect cannot register depth for us (Debian's fakenect serves only 11-bit
depth), the fakenect recording writer to encode, and the synthetic Kinect to put its noise on the
disparity the sensor really measures.
Resolution: ≈ 3 mm at 1 m, 12 mm at 2 m, 49 mm at 4 m.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

RAW_SLOPE = -0.0030711016
"""A of z = 1 / (raw·A + B), 1/m per disparity step."""
RAW_OFFSET = 3.3309495161
"""B of z = 1 / (raw·A + B), 1/m."""
RAW_NO_READING = 2047
MAX_RANGE_MM = 10_000
"""Readings beyond 10 m are noise; they become 0 (no reading)."""


def _build_lut() -> npt.NDArray[np.uint16]:
    raw = np.arange(2048, dtype=np.float64)
    denom = raw * RAW_SLOPE + RAW_OFFSET
    with np.errstate(divide="ignore"):
        mm = np.where(denom > 0, 1000.0 / np.where(denom > 0, denom, 1.0), 0.0)
    mm[(mm > MAX_RANGE_MM) | (mm < 0)] = 0.0
    mm[RAW_NO_READING] = 0.0
    return np.round(mm).astype(np.uint16)


RAW_TO_MM = _build_lut()
"""2048-entry lookup table: raw 11-bit value → depth in mm (0 = no reading)."""


def raw_to_mm(raw: npt.NDArray[np.uint16]) -> npt.NDArray[np.uint16]:
    """Convert a raw 11-bit depth image to millimetres (values above 2047 are masked to 11 bits)."""
    out: npt.NDArray[np.uint16] = RAW_TO_MM[np.asarray(raw, dtype=np.uint16) & 0x07FF]
    return out


def mm_to_raw(depth_mm: npt.NDArray[np.uint16]) -> npt.NDArray[np.uint16]:
    """Inverse of :func:`raw_to_mm` (nearest raw value); 0 or out of range → 2047 (no reading).

    The nearest the model can express is raw 0 ≈ 300 mm; nearer (and 0) becomes "no reading".
    """
    mm = np.asarray(depth_mm, dtype=np.float64)
    valid = (mm >= RAW_TO_MM[0]) & (mm <= MAX_RANGE_MM)
    with np.errstate(divide="ignore", invalid="ignore"):
        raw = np.round((1000.0 / np.where(valid, mm, 1.0) - RAW_OFFSET) / RAW_SLOPE)
    raw = np.clip(raw, 0, RAW_NO_READING - 1)
    return np.where(valid, raw, RAW_NO_READING).astype(np.uint16)
