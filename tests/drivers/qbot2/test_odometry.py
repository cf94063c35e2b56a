"""Kobuki dead reckoning: wrap-around of encoders and clock, heading fusion, stamps, battery."""

from __future__ import annotations

import math

import pytest

from qbotd.codecs import kobuki as p
from qbotd.codecs.kobuki import battery_percent
from qbotd.core.geometry import Pose2D
from qbotd.drivers.qbot2.base import battery_state, safety_state
from qbotd.drivers.qbot2.odometry import KobukiOdometry, OdometryParams, delta16

B = 0.23


def sample(ts: int, left: int, right: int, **kw: int) -> p.BasicSensorData:
    fields = dict(bumper=0, wheel_drop=0, cliff=0, left_pwm=0, right_pwm=0, buttons=0, charger=0, battery_dv=160, overcurrent=0)
    fields.update(kw)
    return p.BasicSensorData(timestamp_ms=ts & 0xFFFF, left_encoder=left & 0xFFFF, right_encoder=right & 0xFFFF, **fields)


def test_delta16_wraps_both_ways() -> None:
    assert delta16(5, 65530) == 11
    assert delta16(65530, 5) == -11
    assert delta16(100, 100) == 0


def drive(odo: KobukiOdometry, ticks_per_step: tuple[int, int], steps: int, start_ts: int, start_ticks: int, gyro_cdeg_per_step: float | None = None) -> None:
    left = right = start_ticks
    ts = start_ts
    angle = 0.0
    odo.update(sample(ts, left, right), p.Inertial(0, 0) if gyro_cdeg_per_step is not None else None, 0.0)
    for k in range(1, steps + 1):
        left += ticks_per_step[0]
        right += ticks_per_step[1]
        ts += 20
        inertial = None
        if gyro_cdeg_per_step is not None:
            angle += gyro_cdeg_per_step
            wrapped = (angle + 18000) % 36000 - 18000
            inertial = p.Inertial(int(round(wrapped)), 0)
        odo.update(sample(ts, left, right), inertial, 0.02 * k + 0.003)


def test_straight_line_across_encoder_and_clock_wrap() -> None:
    odo = KobukiOdometry(OdometryParams(wheel_base_m=B))
    # 1 m at 0.5 m/s: 117.2442 ticks per 20 ms step ≈ 117, starting near both wraps
    drive(odo, (117, 117), 100, start_ts=65_000, start_ticks=65_000)
    o = odo.current
    assert o.pose.x_m == pytest.approx(100 * 117 / p.TICKS_PER_M, abs=1e-9)
    assert o.pose.y_m == pytest.approx(0.0, abs=1e-12)
    assert o.linear_mps == pytest.approx(117 / p.TICKS_PER_M / 0.02)
    assert o.frame_id == "world"  # the start-pose assumption: what fleet peers accept


def test_turn_in_place_from_encoders_alone() -> None:
    odo = KobukiOdometry(OdometryParams(wheel_base_m=B))
    drive(odo, (-20, 20), 50, start_ts=0, start_ticks=0)
    expected = wrap(50 * 40 / p.TICKS_PER_M / B)
    assert odo.current.pose.theta_rad == pytest.approx(expected)
    assert odo.current.pose.x_m == pytest.approx(0.0, abs=1e-12)


def wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def test_heading_follows_the_gyro_when_encoders_slip() -> None:
    # wheels report a turn of half the true rate (slip); the gyro reports the true rate, across ±180°
    odo = KobukiOdometry(OdometryParams(wheel_base_m=B, gyro_weight=1.0))
    drive(odo, (-10, 10), 200, start_ts=0, start_ticks=0, gyro_cdeg_per_step=150.0)
    assert odo.current.pose.theta_rad == pytest.approx(wrap(math.radians(200 * 1.5)), abs=math.radians(0.02))
    blended = KobukiOdometry(OdometryParams(wheel_base_m=B, gyro_weight=0.98))
    drive(blended, (-10, 10), 50, start_ts=0, start_ticks=0, gyro_cdeg_per_step=150.0)
    enc = 20 / p.TICKS_PER_M / B
    assert blended.current.pose.theta_rad == pytest.approx(50 * (0.98 * math.radians(1.5) + 0.02 * enc), abs=1e-3)


def test_start_pose_is_the_odom_origin_pose() -> None:
    odo = KobukiOdometry(OdometryParams(wheel_base_m=B), Pose2D(1.0, 2.0, math.pi / 2))
    drive(odo, (117, 117), 10, start_ts=0, start_ticks=0)
    assert odo.current.pose.x_m == pytest.approx(1.0, abs=1e-9)
    assert odo.current.pose.y_m == pytest.approx(2.0 + 10 * 117 / p.TICKS_PER_M)


def test_stamps_use_the_base_clock_mapped_onto_the_host_clock() -> None:
    odo = KobukiOdometry(OdometryParams(wheel_base_m=B))
    jitter = [0.004, 0.0, 0.009, 0.001, 0.006, 0.002, 0.0, 0.008]
    stamps = []
    for k, j in enumerate(jitter):
        # base samples every 20 ms (clock wraps after the first), host sees them 5–14 ms late
        odo.update(sample(65_530 + 20 * k, 0, 0), None, 100.0 + 0.02 * k + 0.005 + j)
        stamps.append(odo.current.stamp_s)
    spacing = [b - a for a, b in zip(stamps[-4:], stamps[-3:])]
    assert spacing == pytest.approx([0.02] * 3, abs=2e-5)  # only the drift allowance
    assert stamps[-1] == pytest.approx(100.0 + 0.02 * 7 + 0.005, abs=1e-4)


def test_battery_and_charger() -> None:
    assert battery_percent(16.5) == pytest.approx(100.0)
    assert battery_percent(13.2) == pytest.approx(5.0)
    assert battery_percent(12.0) == 0.0
    state = battery_state(sample(0, 0, 0, battery_dv=150, charger=22))
    assert state.voltage_v == pytest.approx(15.0)
    assert state.percent == pytest.approx(95 * 1.8 / 3.3 + 5)
    assert state.charging and state.charger == "adapter_charging"
    assert battery_state(sample(0, 0, 0, charger=2)).charger == "dock_charged"
    assert not battery_state(sample(0, 0, 0, charger=2)).charging


def test_safety_bits_map_to_named_sensors() -> None:
    s = safety_state(sample(0, 0, 0, bumper=0x05, wheel_drop=0x02, cliff=0x02), 1.5)
    assert set(s.active()) == {"bumper_right", "bumper_left", "wheel_drop_left", "cliff_center"}
    assert s.stamp_s == 1.5 and s.triggered
    assert not safety_state(sample(0, 0, 0), 0.0).triggered
