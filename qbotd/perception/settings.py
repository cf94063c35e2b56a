"""Vision settings (the ``[vision]`` table of ``robot.toml``)."""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

UInt8 = Annotated[int, msgspec.Meta(ge=0, le=255)]
Hue = Annotated[int, msgspec.Meta(ge=0, le=179)]
Fraction = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]


class VisionSettings(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """How the target is found.  Colour ranges are inclusive; hue is OpenCV's 0–179.

    A hue range with ``hsv_lower[0] > hsv_upper[0]`` wraps through red (e.g. 170 → 10).
    """

    method: Literal["learned", "scored", "largest", "hough", "mog2"] = "learned"
    """``learned``: colour-likelihood proposals checked by the shipped CNN verifier
    (``perception.detector``); ``scored``: the hand-tuned colour, shape and context rules;
    ``largest``: the seed's biggest blob; ``hough``, ``mog2``: the alternatives."""
    model_file: str = ""
    """The learned detector's model file ("" = the one shipped in the package)."""
    proposals: Annotated[int, msgspec.Meta(ge=1, le=64)] = 12
    """Proposals per frame the learned detector's verifier scores."""
    color_space: Literal["hsv", "rgb"] = "hsv"
    hsv_lower: tuple[Hue, UInt8, UInt8] = (20, 100, 40)
    hsv_upper: tuple[Hue, UInt8, UInt8] = (35, 255, 255)
    rgb_lower: tuple[UInt8, UInt8, UInt8] = (150, 120, 0)
    rgb_upper: tuple[UInt8, UInt8, UInt8] = (255, 255, 90)
    connectivity: Literal[4, 8] = 8
    min_area_px: Annotated[int, msgspec.Meta(ge=1)] = 20
    """Smallest blob, in full-resolution pixels."""
    target_diameter_m: Annotated[float, msgspec.Meta(gt=0.0, le=2.0)] = 0.24
    calibration_file: str = ""
    """A calibration TOML written by ``qbotd vision calibrate`` or the recalibration mode; "" = none."""
    downscale: Annotated[int, msgspec.Meta(ge=1, le=4)] = 2
    """Threshold and label at 1/downscale resolution, then refine the winner at full resolution."""
    fine_fallback: bool = True
    """When the coarse search finds nothing convincing, search again at full resolution."""
    evidence_blobs: bool = True
    """In the full-resolution fallback, also propose the peaks of the learned colour evidence's
    centre-surround contrast (small far balls whose pixels barely reach the colour threshold);
    needs a calibration that learned ``evidence_min_contrast``."""
    self_training: bool = True
    """Mix recent confirmed detections (and their frames' background) into a learned colour
    model, causally and with a bounded weight (``perception.selftrain``); needs a calibration
    that stored its colour histograms (``qbotd vision calibrate`` and the recalibration mode
    write them)."""
    self_training_weight: Annotated[float, msgspec.Meta(gt=0.0, le=1.0)] = 0.15
    """The online histograms' largest share of the mixture."""
    min_confidence: Fraction = 0.15
    """Below this the best candidate is reported as rejected, not detected."""
    size_tolerance: Annotated[float, msgspec.Meta(gt=0.0, le=1.0)] = 0.5
    """Apparent radius may differ from the sphere's expected radius at the measured range by this
    fraction (larger allowed down to 1 − tolerance·1.5 for a partly hidden ball)."""
    depth_min_m: Annotated[float, msgspec.Meta(ge=0.0, le=5.0)] = 0.5
    depth_max_m: Annotated[float, msgspec.Meta(gt=0.5, le=20.0)] = 4.0
    """The depth sensor's reliable range (Kinect v1: 0.5–4 m).  A blob with no depth reading must be
    small enough to be a target beyond ``depth_max_m`` or big enough to be nearer than
    ``depth_min_m``."""
    obstacle_margin_m: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] = 0.05
    """Added to the robot radius on each side to make the driving corridor."""
    obstacle_floor_margin_m: Annotated[float, msgspec.Meta(ge=0.0, le=0.5)] = 0.04
    """Points lower than this above the floor are floor, not obstacles."""
    obstacle_max_height_m: Annotated[float, msgspec.Meta(gt=0.0, le=3.0)] = 0.8
    """Points higher than this (overhangs the robot passes under) are ignored."""
    obstacle_sectors: Annotated[int, msgspec.Meta(ge=1, le=64)] = 7
    obstacle_sector_range_m: Annotated[float, msgspec.Meta(gt=0.0, le=10.0)] = 1.0
    obstacle_min_points: Annotated[int, msgspec.Meta(ge=1)] = 3
    """Depth points (every 8th pixel) needed to call something an obstacle: speckle is ignored."""
