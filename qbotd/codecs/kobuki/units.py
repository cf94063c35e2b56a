"""Kobuki units and the (v, ω) ↔ (speed, radius) rules of its base-control command."""

from __future__ import annotations

import math

TICKS_PER_M = 11724.42
"""Encoder ticks per metre of wheel travel (52 ticks/rev × 6545/132 gear ÷ (2π·0.035 m))."""
M_PER_TICK = 1.0 / TICKS_PER_M
FIRMWARE_WHEEL_BASE_M = 0.23
"""The wheel base the Kobuki firmware uses to turn (speed, radius) into wheel speeds."""
GYRO_DEG_PER_DIGIT = 0.00875



def battery_percent(voltage_v: float) -> float:
    """Kobuki's charge estimate of its 4S Li-ion pack: 95·(V − 13.2)/(16.5 − 13.2) + 5, clipped to
    [0, 100] %.  The real base's driver and the fake world both report it."""
    return max(0.0, min(100.0, 95.0 * (voltage_v - 13.2) / (16.5 - 13.2) + 5.0))


_INT16_MIN, _INT16_MAX = -32768, 32767
_EPSILON = 1e-4



def _int16(value: float) -> int:
    """Truncate toward zero and clamp to int16."""
    return max(_INT16_MIN, min(_INT16_MAX, int(value)))


def velocity_to_speed_radius(
    linear_mps: float, angular_radps: float, wheel_base_m: float
) -> tuple[int, int]:
    """(v, ω) → Base Control (speed mm/s, radius mm), exactly as the reference driver does it.

    A radius beyond int16 is a straight line to within 1/32.767 m⁻¹ of curvature: it is sent as
    radius 0 (the reference driver's int16 cast would wrap it into a tight turn instead).  A radius
    under 2 mm is sent as a turn in place: truncated it would be ±1, the turn-in-place code, and
    −1 with the arc's speed (R − b/2)·ω spins the wrong way (the reference driver sends it).
    Non-finite input is a stop.
    """
    v, w = linear_mps, angular_radps
    if not (math.isfinite(v) and math.isfinite(w)):
        return 0, 0
    if abs(w) < _EPSILON:
        return _int16(1000.0 * v), 0
    radius_mm = 1000.0 * v / w
    if abs(v) < _EPSILON or abs(radius_mm) < 2.0:
        return _int16(1000.0 * wheel_base_m * w / 2.0), 1
    if abs(radius_mm) > _INT16_MAX:
        return _int16(1000.0 * v), 0
    half_mm = 1000.0 * wheel_base_m / 2.0
    speed = (radius_mm + half_mm) * w if radius_mm > 0 else (radius_mm - half_mm) * w
    return _int16(speed), _int16(radius_mm)


def speed_radius_to_wheels(
    speed_mm_s: int, radius_mm: int, wheel_base_m: float = FIRMWARE_WHEEL_BASE_M
) -> tuple[float, float]:
    """Base Control → (left, right) wheel rim speeds in m/s, the way the firmware executes it.

    radius 0 drives straight; |radius| = 1 turns in place with ``speed`` on the right wheel
    (counter-clockwise for speed > 0); otherwise ``speed`` is the outer wheel of an arc of
    ``radius`` mm (R > 0 counter-clockwise).
    """
    speed = speed_mm_s / 1000.0
    if radius_mm == 0:
        return speed, speed
    if abs(radius_mm) == 1:
        return -speed, speed
    radius = radius_mm / 1000.0
    half = wheel_base_m / 2.0
    omega = speed / (radius + half) if radius > 0 else speed / (radius - half)
    return omega * (radius - half), omega * (radius + half)
