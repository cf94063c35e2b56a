"""What perception hands to estimation and behaviors: typed, immutable, SI units.

Bearing sign convention (REP-103): positive to the robot's left.  With ξx = u − cx the image-plane
offset to the right, ``bearing_rad = −atan(ξx/f)``, so the seed's pursuit law
``ω = −K_ω atan(ξx/f)`` is ``ω = K_ω · bearing_rad``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class TargetObservation:
    """The target as seen in one frame.  When ``detected`` is False only the timing fields and
    ``reason`` are meaningful."""

    detected: bool
    stamp_s: float
    """The frame's timestamp, on the driver's clock."""
    processing_ms: float = 0.0
    u_px: float = math.nan
    v_px: float = math.nan
    radius_px: float = math.nan
    bearing_rad: float = math.nan
    range_m: float = math.nan
    """Distance from the camera to the sphere's centre; NaN when depth gave no reading."""
    x_m: float = math.nan
    """Target centre in the robot frame (x forward, y left), metres."""
    y_m: float = math.nan
    confidence: float = 0.0
    """0–1: how sure perception is that this is the target."""
    reason: str = ""
    """Why nothing was detected, or why the best candidate was rejected."""

    @classmethod
    def missing(cls, stamp_s: float, reason: str, processing_ms: float = 0.0) -> TargetObservation:
        return cls(False, stamp_s, processing_ms, reason=reason)


@dataclass(frozen=True, slots=True)
class ObstacleReport:
    """The nearest obstacle in the driving corridor, and which angular sectors are free.

    ``sectors_free`` lists, left to right across the field of view, whether each sector is free up
    to ``sector_range_m`` (True) or blocked; ``sector_bearings_rad`` gives each sector's centre
    bearing (REP-103, positive left).
    """

    stamp_s: float
    nearest_m: float = math.inf
    """Distance ahead to the nearest obstacle inside the corridor; inf = corridor free."""
    nearest_bearing_rad: float = 0.0
    sector_bearings_rad: tuple[float, ...] = ()
    sectors_free: tuple[bool, ...] = ()
    sector_range_m: float = 0.0
    valid_fraction: float = 1.0
    """Fraction of corridor pixels with a depth reading (low = the sensor is unsure)."""


@dataclass(frozen=True, slots=True)
class Perception:
    """Everything perception produced from one frame."""

    target: TargetObservation
    obstacles: ObstacleReport
    frame_seq: int = 0
    extras: dict[str, float] = field(default_factory=dict)
