"""Checking frames and reading image files into the arrays perception works on.

RGB images are ``uint8`` H×W×3 in RGB order; depth is ``uint16`` millimetres with 0 = no reading
(the ``RgbdFrame`` contract).  Files are read with OpenCV; a depth PNG's raw units are converted
with ``depth_scale_m`` (metres per raw unit, e.g. 1/5000 for the TUM benchmark, 1/1000 for
millimetre PNGs).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from qbotd.perception.errors import FrameError

RgbArray = npt.NDArray[np.uint8]
DepthArray = npt.NDArray[np.uint16]
MAX_DEPTH_MM = 65535


def check_rgb(rgb: Any) -> RgbArray:
    """Return ``rgb`` if it is a non-empty uint8 H×W×3 array, else raise ``FrameError``."""
    if not isinstance(rgb, np.ndarray):
        raise FrameError(f"rgb: expected a numpy array, got {type(rgb).__name__}")
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise FrameError(f"rgb: expected shape H×W×3, got {tuple(rgb.shape)}")
    if rgb.shape[0] < 8 or rgb.shape[1] < 8:
        raise FrameError(f"rgb: image is empty or too small ({rgb.shape[1]}×{rgb.shape[0]} px)")
    if rgb.dtype != np.uint8:
        raise FrameError(f"rgb: expected dtype uint8, got {rgb.dtype}")
    return rgb


def check_depth(depth: Any, rgb_shape: tuple[int, ...]) -> DepthArray | None:
    """Return ``depth`` (uint16 mm, same H×W as the RGB) or None for an absent/size-0 depth image."""
    if depth is None:
        return None
    if not isinstance(depth, np.ndarray):
        raise FrameError(f"depth: expected a numpy array, got {type(depth).__name__}")
    if depth.size == 0:
        return None
    if depth.ndim != 2:
        raise FrameError(f"depth: expected shape H×W, got {tuple(depth.shape)}")
    if depth.dtype != np.uint16:
        raise FrameError(f"depth: expected dtype uint16 (millimetres), got {depth.dtype}")
    if depth.shape != rgb_shape[:2]:
        raise FrameError(
            f"depth: size {depth.shape[1]}×{depth.shape[0]} does not match the RGB image "
            f"{rgb_shape[1]}×{rgb_shape[0]}"
        )
    return depth


def read_rgb(path: Path) -> RgbArray:
    """Read a colour image file (PNG, JPEG, …) as RGB uint8."""
    import cv2

    if not path.is_file():
        raise FrameError(f"{path}: no such file")
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise FrameError(f"{path}: not a readable image")
    return check_rgb(np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), dtype=np.uint8))


def read_depth_mm(path: Path, depth_scale_m: float) -> DepthArray:
    """Read a single-channel 16-bit depth PNG and convert its raw units to millimetres.

    Raw 0 stays 0 (no reading); readings beyond 65.535 m saturate.
    """
    import cv2

    if not path.is_file():
        raise FrameError(f"{path}: no such file")
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise FrameError(f"{path}: not a readable image")
    if raw.ndim != 2:
        raise FrameError(f"{path}: depth must be a single-channel image, got {raw.shape[2]} channels")
    if raw.dtype != np.uint16:
        raise FrameError(f"{path}: depth must be 16-bit, got {raw.dtype}")
    return depth_to_mm(np.asarray(raw, dtype=np.uint16), depth_scale_m)


def depth_to_mm(raw: npt.NDArray[np.uint16], depth_scale_m: float) -> DepthArray:
    """Convert raw depth units (``depth_scale_m`` metres each) to uint16 millimetres, 0 kept as 0."""
    if not depth_scale_m > 0:
        raise FrameError(f"depth scale must be > 0 m per unit, got {depth_scale_m}")
    mm = np.rint(raw.astype(np.float64) * (depth_scale_m * 1000.0))
    out: DepthArray = np.clip(mm, 0, MAX_DEPTH_MM).astype(np.uint16)
    return out
