"""Kobuki dead reckoning: wheel encoders for distance, the base's gyro for heading.

Pure and clock-free: each Basic Sensor Data sample (plus the Inertial sample of the same packet)
goes in with the host time it arrived, an :class:`~qbotd.drivers.contracts.Odometry` comes out.

- Encoders are 16-bit and wrap: Δticks = int16((cur − last) & 0xFFFF); 11724.42 ticks per metre.
- The base's millisecond clock is 16-bit and wraps every 65.536 s: Δt = ((ts − last) & 0xFFFF) ms.
  It is unwrapped to a continuous base time and mapped onto the host clock with a min-filtered
  offset (arrival is always *after* sampling, so the smallest arrival − base-time difference is the
  best offset; it may creep up by ``drift_s_per_s`` to follow clock drift).  Odometry stamps thus
  have the base's 1 ms sample spacing on the host clock, free of USB/scheduling jitter.
- Heading: a complementary blend of the gyro's heading change and the encoders'
  (``gyro_weight`` = 0.98 by default — the gyro does not slip, the encoders drift less at rest).
  A gyro step that disagrees with the encoders by more than ``gyro_jump_rad`` (a gyro reset) is
  ignored for that sample.
- Position is integrated along the chord at the mid-step heading (second-order accurate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from qbotd.codecs.kobuki import M_PER_TICK, BasicSensorData, Inertial
from qbotd.core.geometry import Pose2D, wrap_angle
from qbotd.core.robot import Odometry


def delta16(current: int, last: int) -> int:
    """Signed difference of two wrapping 16-bit counters."""
    diff = (current - last) & 0xFFFF
    return diff - 0x10000 if diff >= 0x8000 else diff


@dataclass(frozen=True, slots=True)
class OdometryParams:
    wheel_base_m: float
    m_per_tick: float = M_PER_TICK
    gyro_weight: float = 0.98
    gyro_jump_rad: float = 0.5
    drift_s_per_s: float = 1e-4
    frame_id: str = "world"
    """The shared world frame, by assumption: the pose starts at the configured start pose in it and
    is dead-reckoned from there (no global localization corrects the drift)."""


class KobukiOdometry:
    """Integrates Kobuki feedback into a pose in the shared world frame, from the start pose."""

    def __init__(self, params: OdometryParams, start_pose: Pose2D = Pose2D()) -> None:
        self.params = params
        self._pose = start_pose
        self.reset()

    def reset(self, pose: Pose2D | None = None) -> None:
        """Forget the counters (after a reconnect the base may have rebooted); keep the pose."""
        if pose is not None:
            self._pose = pose
        self._last: BasicSensorData | None = None
        self._last_gyro: float | None = None
        self._base_time_s = 0.0
        self._offset_s: float | None = None
        self._last_arrival_s = 0.0
        self._linear_mps = 0.0
        self._angular_radps = 0.0
        self._stamp_s = 0.0
        self.samples = 0

    @property
    def current(self) -> Odometry:
        return Odometry(
            stamp_s=self._stamp_s,
            pose=self._pose,
            linear_mps=self._linear_mps,
            angular_radps=self._angular_radps,
            frame_id=self.params.frame_id,
        )

    def _stamp(self, dt_s: float, arrival_s: float) -> float:
        self._base_time_s += dt_s
        candidate = arrival_s - self._base_time_s
        if self._offset_s is None:
            self._offset_s = candidate
        else:
            creep = self.params.drift_s_per_s * max(0.0, arrival_s - self._last_arrival_s)
            self._offset_s = min(self._offset_s + creep, candidate)
        self._last_arrival_s = arrival_s
        return self._base_time_s + self._offset_s

    def update(self, basic: BasicSensorData, inertial: Inertial | None, arrival_s: float) -> Odometry:
        """Fold one feedback sample in; returns the new odometry."""
        gyro = inertial.angle_rad if inertial is not None else None
        last, self._last = self._last, basic
        if last is None:
            self._last_gyro = gyro
            self._stamp_s = self._stamp(0.0, arrival_s)
            self.samples += 1
            return self.current
        p = self.params
        dt_s = ((basic.timestamp_ms - last.timestamp_ms) & 0xFFFF) / 1000.0
        d_left = delta16(basic.left_encoder, last.left_encoder) * p.m_per_tick
        d_right = delta16(basic.right_encoder, last.right_encoder) * p.m_per_tick
        ds = 0.5 * (d_left + d_right)
        dtheta = (d_right - d_left) / p.wheel_base_m
        if gyro is not None and self._last_gyro is not None:
            dgyro = wrap_angle(gyro - self._last_gyro)
            if abs(dgyro - dtheta) <= p.gyro_jump_rad:
                dtheta = p.gyro_weight * dgyro + (1.0 - p.gyro_weight) * dtheta
        self._last_gyro = gyro
        theta = self._pose.theta_rad
        mid = theta + 0.5 * dtheta
        self._pose = Pose2D(
            self._pose.x_m + ds * math.cos(mid),
            self._pose.y_m + ds * math.sin(mid),
            wrap_angle(theta + dtheta),
        )
        if dt_s > 0.0:
            self._linear_mps = ds / dt_s
            self._angular_radps = dtheta / dt_s
        self._stamp_s = self._stamp(dt_s, arrival_s)
        self.samples += 1
        return self.current
