"""Gyro-aided odometry heading in the fake world (as the QBot2 driver blends it: 98 % gyro).

Slip moves the true pose without the encoders seeing it, so encoder-only heading drifts by the
slip fraction of every radian turned; a gyro sees the true rotation and drifts only by its own
bias and scale error.
"""

from __future__ import annotations

import math
import statistics

import pytest

from qbotd.core.geometry import wrap_angle
from qbotd.testing.scenarios import scenario
from qbotd.world.world import World

SPIN_RADPS = 1.0
SPIN_S = 30.0


def _heading_error_after_spin(seed: int = 3, **noise: float) -> float:
    """Spin in place for 30 s (≈ 4.8 turns); odometry heading − true heading, rad."""
    world = World(scenario(noise={"seed": seed, **noise}))
    t = 0.0
    while t < SPIN_S - 1e-9:
        t = min(SPIN_S, t + 0.1)
        world.command_velocity("qbot1", 0.0, SPIN_RADPS)
        world.advance_to(t)
    return wrap_angle(world.odometry("qbot1").pose.theta_rad - world.pose("qbot1").theta_rad)


def test_slip_makes_encoder_heading_drift_and_the_gyro_removes_it() -> None:
    encoders = _heading_error_after_spin(slip_fraction=0.01)
    blended = _heading_error_after_spin(slip_fraction=0.01, gyro_weight=0.98)
    turned = abs(World(scenario()).pose("qbot1").theta_rad) + SPIN_RADPS * SPIN_S
    # Encoder-only: about the slipped fraction of ~30 rad turned (odometry thinks it turned more).
    assert encoders > 0.5 * 0.01 * turned
    # Gyro-aided: only the encoders' 2 % share of that error remains.
    assert abs(blended) < 0.03 * abs(encoders) + 1e-6


def test_gyro_scale_error_drifts_in_proportion_to_rotation() -> None:
    errors = [
        _heading_error_after_spin(seed=s, gyro_weight=1.0, gyro_scale_std=0.002) / (SPIN_RADPS * SPIN_S)
        for s in range(12)
    ]
    # Every robot's error is its own scale factor (constant per robot), spread like N(0, 0.2 %).
    assert 0.0008 < statistics.pstdev(errors) < 0.004
    assert len({round(e, 6) for e in errors}) == len(errors)


def test_gyro_bias_drifts_a_robot_at_rest() -> None:
    rates = []
    for seed in range(12):
        world = World(scenario(noise={"seed": seed, "gyro_weight": 0.98, "gyro_bias_std_dps": 0.02}))
        world.advance_to(60.0)
        rates.append(math.degrees(world.odometry("qbot1").pose.theta_rad - world.pose("qbot1").theta_rad) / 60.0)
    # 0.98 × N(0, 0.02 °/s): about a degree a minute.
    assert 0.007 < statistics.pstdev(rates) < 0.04
    assert world.pose("qbot1").theta_rad == pytest.approx(0.0)  # the robot itself never turned


def test_gyro_bias_max_clips_the_drawn_biases_and_leaves_the_others() -> None:
    def drift_dps(seed: int, **noise: float) -> float:
        world = World(scenario(noise={"seed": seed, "gyro_weight": 1.0, "gyro_bias_std_dps": 0.02, **noise}))
        world.advance_to(60.0)
        return math.degrees(world.odometry("qbot1").pose.theta_rad - world.pose("qbot1").theta_rad) / 60.0

    free = [drift_dps(seed) for seed in range(40)]
    bounded = [drift_dps(seed, gyro_bias_max_dps=0.0333) for seed in range(40)]
    assert max(abs(r) for r in free) > 0.04  # the Gaussian's tail passes Yujin's worst case
    assert max(abs(r) for r in bounded) <= 0.0333 + 1e-6
    for f, b in zip(free, bounded):  # draws inside the bound are untouched
        if abs(f) < 0.0333:
            assert b == pytest.approx(f, abs=1e-9)


def test_gyro_errors_do_not_change_the_encoder_noise_stream() -> None:
    plain = {"seed": 5, "odom_noise_std": 0.01, "slip_fraction": 0.01}
    a = _heading_error_after_spin(**plain)
    b = _heading_error_after_spin(**plain, gyro_bias_std_dps=0.5, gyro_scale_std=0.01)  # weight 0: unused
    assert a == b
