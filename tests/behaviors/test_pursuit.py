"""The vision pursuit law (unit behaviour, obstacles, lost target) and its closed-loop evaluation."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from qbotd.behaviors.pursuit import (
    PursuitGains,
    PursuitLaw,
    closing_speed,
    free_heading,
    obstacle_speed_scale,
)
from qbotd.behaviors.settings import ControlSettings
from qbotd.core.kinematics import body_to_wheels
from qbotd.core.observation import ObstacleReport, TargetObservation
from qbotd.core.robot import DriverLimits
from qbotd.sim.pursuit import PursuitScenario, PursuitSetup, evaluate, run_pursuit
from qbotd.world.scene import Box

LIMITS = DriverLimits()
PLAIN = PursuitGains(feedforward=False, brake_fraction=0.0)  # the plain proportional law


def seen(bearing: float, range_m: float, stamp: float = 0.0) -> TargetObservation:
    return TargetObservation(True, stamp, bearing_rad=bearing, range_m=range_m)


def test_heading_law_is_k_omega_times_bearing() -> None:
    law = PursuitLaw(PLAIN)
    left = law.step(seen(0.2, 0.8), None, LIMITS, 0.02)
    assert left.angular_radps == pytest.approx(PLAIN.k_omega * 0.2)  # target left → turn left
    right = law.step(seen(-0.3, 0.8, 0.1), None, LIMITS, 0.02)
    assert right.angular_radps == pytest.approx(-PLAIN.k_omega * 0.3)


def test_speed_law_regulates_to_the_standoff() -> None:
    law = PursuitLaw(PLAIN)
    far = law.step(seen(0.0, 1.2), None, LIMITS, 0.02)
    assert far.linear_mps == pytest.approx(PLAIN.k_v * (1.2 - PLAIN.standoff_m))
    assert law.step(seen(0.0, 0.8, 0.1), None, LIMITS, 0.02).linear_mps == pytest.approx(0.0)
    assert law.step(seen(0.0, 0.5, 0.2), None, LIMITS, 0.02).linear_mps == 0.0  # clamped: never closer
    assert law.step(seen(0.0, 3.9, 0.3), None, LIMITS, 0.02).linear_mps == pytest.approx(PLAIN.max_linear_mps)


@given(
    bearing=st.floats(-0.6, 0.6),
    ranges=st.lists(st.floats(0.3, 4.0) | st.just(math.nan), min_size=1, max_size=20),
    feedforward=st.booleans(),
)
def test_never_drives_into_the_target_and_never_reverses_by_default(bearing: float, ranges: list[float], feedforward: bool) -> None:
    gains = PursuitGains(feedforward=feedforward)
    law = PursuitLaw(gains)
    for i, r in enumerate(ranges):
        cmd = law.step(seen(bearing, r, i / 30), None, LIMITS, 1 / 30)
        assert cmd.is_finite() and cmd.linear_mps >= 0.0
        if math.isfinite(r) and r <= gains.standoff_m and not feedforward:
            assert cmd.linear_mps == 0.0
        left, right = body_to_wheels(cmd.linear_mps, cmd.angular_radps, LIMITS.wheel_base_m)
        assert max(abs(left), abs(right)) <= LIMITS.max_wheel_speed_mps + 1e-12


def test_reverse_only_when_allowed_and_only_away() -> None:
    law = PursuitLaw(PursuitGains(feedforward=False, max_reverse_mps=0.3))
    assert law.step(seen(0.0, 0.4), None, LIMITS, 0.02).linear_mps == pytest.approx(-0.3)
    assert law.step(seen(0.0, 0.7, 0.1), None, LIMITS, 0.02).linear_mps == pytest.approx(-PLAIN.k_v * 0.1)
    assert law.step(seen(0.0, 1.0, 0.2), None, LIMITS, 0.02).linear_mps > 0


def test_feedforward_matches_a_receding_target() -> None:
    # The robot follows at 0.4 m/s (odometry) and the range stays at the stand-off: the ball
    # recedes at 0.4 m/s, so the law keeps commanding ≈ 0.4 m/s with zero range error.
    law = PursuitLaw(PursuitGains())
    for i in range(30):
        cmd = law.step(seen(0.0, 0.8, i / 30), None, LIMITS, 1 / 30, measured_linear_mps=0.4)
    assert law.target_speed_mps == pytest.approx(0.4, rel=0.01)
    assert cmd.linear_mps == pytest.approx(0.4, rel=0.01)
    # Without odometry the feed-forward is off: the plain law, zero error → zero speed.
    plain = PursuitLaw(PursuitGains())
    for i in range(30):
        cmd = plain.step(seen(0.0, 0.8, i / 30), None, LIMITS, 1 / 30)
    assert cmd.linear_mps == 0.0


def test_frames_are_not_double_counted_at_the_control_rate() -> None:
    law = PursuitLaw(PursuitGains())
    law.step(seen(0.0, 1.0, 0.0), None, LIMITS, 0.02, 0.0)
    law.step(seen(0.0, 1.1, 0.1), None, LIMITS, 0.02, 0.0)
    rate, speed = law.range_rate_mps, law.target_speed_mps
    for _ in range(5):  # the same frame again, as a 50 Hz loop would see it
        law.step(seen(0.0, 1.1, 0.1), None, LIMITS, 0.02, 0.0)
    assert (law.range_rate_mps, law.target_speed_mps) == (rate, speed) and speed > 0


def test_lost_target_coasts_then_searches_toward_the_last_side() -> None:
    gains = PursuitGains(feedforward=False)
    law = PursuitLaw(gains)
    last = law.step(seen(-0.4, 1.5, 1.0), None, LIMITS, 0.02)
    assert law.step(TargetObservation.missing(1.1, "gone"), None, LIMITS, 0.02) == last  # a dropped frame
    search = law.step(TargetObservation.missing(1.0 + gains.coast_s + 0.1, "gone"), None, LIMITS, 0.02)
    assert search.linear_mps == 0.0 and search.angular_radps == pytest.approx(-gains.search_rate_radps)


def test_missing_range_is_predicted_briefly_then_no_forward_motion() -> None:
    law = PursuitLaw(PLAIN)
    law.step(seen(0.0, 2.0, 0.0), None, LIMITS, 0.02)
    assert law.step(seen(0.0, math.nan, 0.5), None, LIMITS, 0.02).linear_mps > 0.0
    assert law.step(seen(0.1, math.nan, 5.0), None, LIMITS, 0.02).linear_mps == 0.0


def test_obstacle_slows_stops_and_steers_to_the_free_sector() -> None:
    law = PursuitLaw(PLAIN)
    bearings = (0.4, 0.2, 0.0, -0.2, -0.4)
    blocked_ahead = ObstacleReport(0.0, 0.6, 0.0, bearings, (True, False, False, True, True), 1.0)
    cmd = law.step(seen(0.05, 2.5), blocked_ahead, LIMITS, 0.02)
    scale = obstacle_speed_scale(0.6, PLAIN.obstacle_stop_m, PLAIN.obstacle_slow_m)
    assert 0 < scale < 1
    # The sector at 0.0 is blocked and the robot's width needs two free sectors: the nearest clear
    # heading is −0.4; the obstacle point dead ahead at 0.6 m must end up ≥ half-width off the path.
    heading = cmd.angular_radps / PLAIN.k_omega
    assert heading <= -0.4
    assert abs(0.6 * math.sin(0.0 - heading)) >= LIMITS.robot_radius_m + PLAIN.side_margin_m
    assert 0 < cmd.linear_mps <= PLAIN.max_linear_mps * math.cos(heading) + 1e-9
    stop = ObstacleReport(0.0, 0.3, 0.0, bearings, (True,) * 5, 1.0)
    assert law.step(seen(0.0, 2.5, 0.1), stop, LIMITS, 0.02).linear_mps == 0.0
    walled = ObstacleReport(0.0, 0.6, 0.0, bearings, (False,) * 5, 1.0)
    only_turn = law.step(seen(0.3, 2.5, 0.2), walled, LIMITS, 0.02)
    assert only_turn.linear_mps == 0.0 and only_turn.angular_radps > 0
    unsure = ObstacleReport(0.0, math.inf, 0.0, bearings, (True,) * 5, 1.0, valid_fraction=0.05)
    careful = PursuitLaw(PursuitGains(feedforward=False, min_valid_fraction=0.1))
    assert careful.step(seen(0.0, 2.5, 0.3), unsure, LIMITS, 0.02).linear_mps == 0.0


def test_the_target_is_not_its_own_obstacle() -> None:
    law = PursuitLaw(PLAIN)
    ball_in_corridor = ObstacleReport(0.0, 0.5, 0.0, (0.0,), (False,), 1.0)
    assert law.step(seen(0.0, 1.1), ball_in_corridor, LIMITS, 0.02).linear_mps == 0.0  # a real obstacle
    ball = ObstacleReport(0.0, 1.1, 0.0, (0.0,), (False,), 1.0)
    assert law.step(seen(0.0, 1.15, 0.1), ball, LIMITS, 0.02).linear_mps == pytest.approx(PLAIN.k_v * 0.35)


def test_free_heading_without_sectors_keeps_the_target() -> None:
    assert free_heading(ObstacleReport(0.0), 0.3) == 0.3


@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True, allow_infinity=True))
def test_garbage_observations_never_give_nan(bearing: float, range_m: float, stamp: float) -> None:
    law = PursuitLaw()
    for _ in range(2):
        cmd = law.step(TargetObservation(True, stamp, bearing_rad=bearing, range_m=range_m), ObstacleReport(stamp, nearest_m=range_m), LIMITS, 0.02)
        assert cmd.is_finite()


def test_gains_from_settings_and_bad_gains() -> None:
    gains = PursuitGains.from_settings(ControlSettings(k_v=0.5, standoff_m=1.0, pursuit_max_reverse_mps=0.2))
    assert (gains.k_v, gains.standoff_m, gains.max_reverse_mps) == (0.5, 1.0, 0.2)
    with pytest.raises(ValueError, match="k_omega"):
        PursuitGains(k_omega=-1.0)
    with pytest.raises(ValueError, match="obstacle_stop_m"):
        PursuitGains(obstacle_stop_m=1.0, obstacle_slow_m=0.5)
    with pytest.raises(ValueError, match="rate"):
        PursuitSetup(control_rate_hz=0.0)


EVAL = PursuitSetup(gains=PursuitGains(k_v=1.2, max_linear_mps=0.7, max_reverse_mps=0.5))


@pytest.mark.slow
def test_pursuit_reaches_and_holds_the_standoff_on_seeded_chases() -> None:
    # 12 seeded runs (4 of each motion, ball up to 0.5 m/s, noisy 30 Hz camera); the 100-run
    # figure is measured by `qbotd pursuit --runs 100` (docs/control.md).
    summary = evaluate(12, EVAL, first_seed=1000)
    assert summary["success_rate"] >= 11 / 12
    assert summary["time_to_reach_s"]["max"] < 15.0
    assert set(summary["by_motion"]) == {"straight", "circle", "random"}


def test_without_reverse_an_oncoming_target_cannot_be_held() -> None:
    # Ball 2 m ahead coming straight at the robot at 0.4 m/s, then past it.
    oncoming = PursuitScenario("straight", 0.4, 2.0, 0.0, math.pi, seed=3)
    short = PursuitSetup(gains=PursuitGains(k_v=1.2, max_linear_mps=0.7), duration_s=8.0)
    clamped = run_pursuit(oncoming, short)
    assert min(clamped.range_m) < 0.8 - 0.1 and not clamped.success and min(clamped.linear_mps) >= 0.0
    backing = run_pursuit(oncoming, PursuitSetup(gains=EVAL.gains, duration_s=8.0))
    assert backing.success and min(backing.linear_mps) < -0.2


def test_pursuit_goes_around_a_box_in_the_way() -> None:
    # A box in the driving corridor (the ball stays visible past its edge): the robot must not
    # touch it and still reach the ball.
    box = Box(1.3, 0.22, 0.3, 0.3, 0.4, (90, 90, 90))
    still = PursuitScenario("straight", 0.0, 3.0, 0.0, 0.0, seed=1)
    run = run_pursuit(still, PursuitSetup(gains=EVAL.gains, duration_s=25.0), boxes=(box,))
    gap = [math.hypot(max(abs(x - box.x_m) - box.size_x_m / 2, 0.0), max(abs(y - box.y_m) - box.size_y_m / 2, 0.0)) for x, y in run.robot_xy]
    assert min(gap) > LIMITS.robot_radius_m
    assert run.time_to_reach_s is not None and run.seen_fraction > 0.9
    assert max(abs(run.robot_xy[:, 1])) > 0.05  # it did steer around
    wide = Box(1.3, 0.0, 0.3, 0.8, 0.15, (90, 90, 90))  # low and wide, dead ahead: no way past
    blocked = run_pursuit(still, PursuitSetup(gains=EVAL.gains, duration_s=10.0), boxes=(wide,))
    stop_gap = min(math.hypot(max(abs(x - wide.x_m) - 0.15, 0.0), max(abs(y) - 0.4, 0.0)) for x, y in blocked.robot_xy)
    assert stop_gap > LIMITS.robot_radius_m and blocked.time_to_reach_s is None  # stops short, safely


def test_closing_speed_is_proportional_near_the_goal_and_brakes_at_a_beyond() -> None:
    k, a = 1.2, 0.4
    knee = a / k**2
    assert closing_speed(0.5 * knee, k, a) == pytest.approx(k * 0.5 * knee)
    assert closing_speed(-0.5 * knee, k, a) == pytest.approx(-k * 0.5 * knee)
    h = 1e-6  # value and slope continuous at the knee
    assert closing_speed(knee + h, k, a) == pytest.approx(k * knee, abs=1e-5)
    assert (closing_speed(knee + 2 * h, k, a) - closing_speed(knee + h, k, a)) / h == pytest.approx(k, rel=1e-3)
    # On the braking branch v² falls by 2a per metre: constant deceleration a along the curve.
    for e1, e2 in ((0.5, 1.0), (1.0, 2.5)):
        assert closing_speed(e2, k, a) ** 2 - closing_speed(e1, k, a) ** 2 == pytest.approx(2 * a * (e2 - e1))
    assert closing_speed(2.0, k, a) < k * 2.0
    assert closing_speed(2.0, k, 0.0) == pytest.approx(k * 2.0)  # brake 0: the plain law


def test_kalman_speed_estimate_beats_the_frame_rate_low_pass_at_long_range() -> None:
    # Ball receding at 0.3 m/s from 3 m (robot still) with the Kinect's σ ≈ 20 mm range noise.
    errors: dict[str, list[float]] = {"kalman": [], "lowpass": []}
    for kind in errors:
        law = PursuitLaw(PursuitGains(range_filter=kind, feedforward=True, max_reverse_mps=0.5))
        noise = np.random.default_rng(7)  # the same noise for both filters
        for i in range(90):
            d = 3.0 + 0.3 * i / 30
            law.step(seen(0.0, d + (0.003 + 0.0019 * d * d) * float(noise.standard_normal()), i / 30), None, LIMITS, 1 / 30, 0.0)
            if i >= 45:
                errors[kind].append(law.target_speed_mps - 0.3)
    rms = {kind: math.sqrt(float(np.mean(np.square(e)))) for kind, e in errors.items()}
    assert rms["kalman"] < 0.1 < rms["lowpass"]


def test_blind_zone_range_comes_from_the_blob_size() -> None:
    # Depth reads while the ball is at 1.0 m (radius 70 px); then it comes to 0.5 m, where the Kinect
    # has no depth: the range follows from the learnt range × radius, and the robot backs away.
    law = PursuitLaw(PursuitGains(max_reverse_mps=0.5))
    for i in range(10):
        law.step(TargetObservation(True, i / 30, radius_px=70.0, bearing_rad=0.0, range_m=1.0), None, LIMITS, 1 / 30, 0.0)
    cmd = law.step(TargetObservation(True, 5.0, radius_px=140.0, bearing_rad=0.0), None, LIMITS, 1 / 30, 0.0)
    assert law.last_range_m == pytest.approx(0.5)
    assert cmd.linear_mps < -0.2
    blind = PursuitLaw(PursuitGains(max_reverse_mps=0.5))  # never had depth: nothing to scale by
    assert blind.step(TargetObservation(True, 5.0, radius_px=140.0, bearing_rad=0.0), None, LIMITS, 1 / 30, 0.0).linear_mps == 0.0


@pytest.mark.slow
def test_close_passes_the_previous_law_lost_are_now_held() -> None:
    # Seeds 100, 106, 133 of `qbotd pursuit --seed 100`: balls coming at the robot at 0.3–0.5 m/s.
    # The proportional law with the frame-rate low-pass overshot into the stand-off band's lower
    # edge (and the depth blind zone); the braking curve and the Kalman speed estimate hold them.
    new = PursuitSetup(gains=EVAL.gains)
    old = PursuitSetup(gains=replace(EVAL.gains, range_filter="lowpass", brake_fraction=0.0))
    for seed in (100, 106, 133):
        scenario = PursuitScenario.random(seed)
        assert run_pursuit(scenario, new).success, seed
        assert not run_pursuit(scenario, old).success, seed


def test_pursuit_filter_and_braking_come_from_the_config() -> None:
    from qbotd.config import load_robot_config
    from qbotd.core.toml import parse_override

    cfg = load_robot_config(
        None, [parse_override("control.pursuit_range_filter=lowpass"), parse_override("control.pursuit_brake_fraction=0.5")]
    )
    gains = PursuitGains.from_settings(cfg.control)
    assert (gains.range_filter, gains.brake_fraction) == ("lowpass", 0.5)
