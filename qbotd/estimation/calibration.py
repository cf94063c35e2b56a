"""The robot's own constants from its raw sensors: gyro bias (still) and wheel base (spinning).

Pure functions of :class:`~qbotd.drivers.contracts.InertialSample` series; the commands that move
the robot and collect them are ``qbotd calibrate gyro|wheelbase`` (:mod:`qbotd.cli.calibrate`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from qbotd.core.errors import QbotdError
from qbotd.core.robot import InertialSample

STILL_TRAVEL_M = 0.002
"""More wheel travel than this during a still measurement: the robot moved (was pushed, drove)."""
STILL_MAX_RATE_RADPS = math.radians(5.0)
"""A mean rate beyond this is not a bias (the Kobuki's is a few °/min): the robot turned."""
STILL_MAX_WOBBLE_RADPS = math.radians(1.0)
"""The rate of any window differing from the mean by more than this: the robot was moved."""


class CalibrationRefused(QbotdError, ValueError):
    """The measurement's premise did not hold (the robot moved, too few samples, no turn)."""


@dataclass(frozen=True, slots=True)
class GyroBias:
    bias_radps: float
    duration_s: float
    samples: int


def gyro_bias(samples: Sequence[InertialSample], windows: int = 4) -> GyroBias:
    """The gyro's rate while the robot stands still; refused if it moved."""
    if len(samples) < 2 * windows:
        raise CalibrationRefused(f"only {len(samples)} samples; measure longer")
    first, last = samples[0], samples[-1]
    duration = last.stamp_s - first.stamp_s
    if duration <= 0.0:
        raise CalibrationRefused("no time passed between the samples")
    travel = max(abs(last.left_m - first.left_m), abs(last.right_m - first.right_m))
    for s in samples:
        travel = max(travel, abs(s.left_m - first.left_m), abs(s.right_m - first.right_m))
    if travel > STILL_TRAVEL_M:
        raise CalibrationRefused(f"the robot moved: the wheels turned {travel * 1000:.0f} mm during the measurement; keep it still")
    bias = (last.gyro_heading_rad - first.gyro_heading_rad) / duration
    if abs(bias) > STILL_MAX_RATE_RADPS:
        raise CalibrationRefused(f"the robot turned at {math.degrees(bias):.1f} deg/s (no gyro bias is that large); keep it still")
    size = len(samples) // windows
    for k in range(windows):
        chunk = samples[k * size : (k + 1) * size]
        dt = chunk[-1].stamp_s - chunk[0].stamp_s
        if dt > 0.0:
            rate = (chunk[-1].gyro_heading_rad - chunk[0].gyro_heading_rad) / dt
            if abs(rate - bias) > STILL_MAX_WOBBLE_RADPS:
                raise CalibrationRefused(f"the heading wobbled ({math.degrees(rate - bias):+.1f} deg/s in one window): the robot was moved")
    return GyroBias(bias, duration, len(samples))


@dataclass(frozen=True, slots=True)
class WheelBase:
    wheel_base_m: float
    gyro_turn_rad: float
    encoder_difference_m: float


def wheel_base(start: InertialSample, end: InertialSample, gyro_bias_radps: float, min_turn_rad: float = math.pi) -> WheelBase:
    """b = (Δright − Δleft) / Δθ_gyro over a spin in place (the gyro does not slip; its bias removed)."""
    turn = end.gyro_heading_rad - start.gyro_heading_rad - gyro_bias_radps * (end.stamp_s - start.stamp_s)
    diff = (end.right_m - end.left_m) - (start.right_m - start.left_m)
    if abs(turn) < min_turn_rad:
        raise CalibrationRefused(f"the robot turned only {math.degrees(turn):.0f} deg; it needs at least {math.degrees(min_turn_rad):.0f}")
    b = diff / turn
    if not 0.1 < b < 0.5:
        raise CalibrationRefused(f"implausible wheel base {b:.3f} m (wheels slipping, or the robot was held?)")
    return WheelBase(b, turn, diff)
