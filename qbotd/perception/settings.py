"""Vision settings (the ``[vision]`` table of ``robot.toml``)."""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

UInt8 = Annotated[int, msgspec.Meta(ge=0, le=255)]
Hue = Annotated[int, msgspec.Meta(ge=0, le=179)]


class VisionSettings(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """How the target is found.  Colour ranges are inclusive; hue is OpenCV's 0–179."""

    method: Literal["scored", "largest", "hough", "mog2"] = "scored"
    color_space: Literal["hsv", "rgb"] = "hsv"
    hsv_lower: tuple[Hue, UInt8, UInt8] = (20, 100, 80)
    hsv_upper: tuple[Hue, UInt8, UInt8] = (35, 255, 255)
    rgb_lower: tuple[UInt8, UInt8, UInt8] = (150, 120, 0)
    rgb_upper: tuple[UInt8, UInt8, UInt8] = (255, 255, 90)
    connectivity: Literal[4, 8] = 8
    min_area_px: Annotated[int, msgspec.Meta(ge=1)] = 20
    target_diameter_m: Annotated[float, msgspec.Meta(gt=0.0, le=2.0)] = 0.24
    calibration_file: str = ""
    """A calibration TOML written by ``qbotd vision calibrate`` or the recalibration mode; "" = none."""
