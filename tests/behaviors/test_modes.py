"""The pure mode behaviors (behaviors/modes.py): state + time + perception in, command out."""

from __future__ import annotations

import math

import pytest

from qbotd.behaviors.modes import (
    DetectionBehavior,
    FollowBehavior,
    ManualBehavior,
    ManualCommand,
    ModeContext,
    Sighting,
    TargetMemory,
)
from qbotd.behaviors.settings import ControlSettings
from qbotd.core.commands import VelocityCommand
from qbotd.core.geometry import Pose2D
from qbotd.core.observation import TargetObservation
from qbotd.core.robot import DriverLimits, SafetyState
from qbotd.core.views import EstimateView

LIMITS = DriverLimits()


def as_tuple(step_command: VelocityCommand) -> tuple[float, float]:
    return (step_command.linear_mps, step_command.angular_radps)


def seen(stamp_s: float, bearing_rad: float, range_m: float = 2.0) -> TargetObservation:
    return TargetObservation(True, stamp_s, bearing_rad=bearing_rad, range_m=range_m, confidence=0.9)


def missing(stamp_s: float) -> TargetObservation:
    return TargetObservation.missing(stamp_s, "no blob")


@pytest.mark.parametrize(
    ("direction", "last_bearing", "sign"),
    [("ccw", -0.5, 1.0), ("cw", 0.5, -1.0), ("last_seen", -0.5, -1.0), ("last_seen", 0.5, 1.0), ("last_seen", None, 1.0)],
)
def test_detection_rotates_in_place_in_the_configured_direction(direction: str, last_bearing: float | None, sign: float) -> None:
    control = ControlSettings(search_direction=direction, search_rate_radps=0.7)  # type: ignore[arg-type]
    last = Sighting(0.0, last_bearing) if last_bearing is not None else None
    step = DetectionBehavior(control).step(ModeContext(10.0, LIMITS, target=missing(9.99), last_seen=last))
    assert step.command.linear_mps == 0.0
    assert step.command.angular_radps == pytest.approx(sign * 0.7)
    assert step.request is None


def test_detection_needs_consecutive_detections_then_requests_follow() -> None:
    behavior = DetectionBehavior(ControlSettings(), confirm_frames=2)
    first = behavior.step(ModeContext(1.00, LIMITS, target=seen(0.99, 0.3)))
    assert first.request is None
    assert first.command.angular_radps > 0.0  # turns toward a target on the left
    repeat = behavior.step(ModeContext(1.02, LIMITS, target=seen(0.99, 0.3)))  # same frame again
    assert repeat.request is None
    lost = behavior.step(ModeContext(1.04, LIMITS, target=missing(1.03)))
    assert lost.request is None
    behavior.step(ModeContext(1.08, LIMITS, target=seen(1.07, -0.2)))
    second = behavior.step(ModeContext(1.11, LIMITS, target=seen(1.10, -0.2)))
    assert second.request is not None and second.request.mode == "follow"
    assert "bearing -11.5 deg" in second.request.cause
    assert second.command.angular_radps < 0.0


def test_detection_ignores_a_stale_detection() -> None:
    step = DetectionBehavior(ControlSettings(), confirm_frames=1).step(ModeContext(5.0, LIMITS, target=seen(3.0, 0.1)))
    assert step.request is None


def test_sighting_is_carried_forward_by_odometry() -> None:
    memory = TargetMemory()
    memory.observe(seen(1.0, 0.0, range_m=2.0), Pose2D(0.0, 0.0, 0.0))
    assert memory.last is not None
    # The robot turned 90° left in place: the target (2 m ahead before) is now to its right.
    assert memory.last.bearing_from(Pose2D(0.0, 0.0, math.pi / 2)) == pytest.approx(-math.pi / 2)
    # It drove 1 m toward it: half the range.
    assert memory.last.range_from(Pose2D(1.0, 0.0, 0.0)) == pytest.approx(1.0)
    memory.observe(missing(2.0), None)
    assert memory.last.stamp_s == 1.0
    assert memory.age_s(3.5) == pytest.approx(2.5)


def test_follow_first_motion_uses_the_bearing_last_seen() -> None:
    follow = FollowBehavior(ControlSettings(), LIMITS, target_lost_s=2.0)
    last = Sighting(10.0, 0.4, 2.0, Pose2D())
    # No observation of its own yet in follow: it turns toward where detection last saw the target.
    step = follow.step(ModeContext(10.5, LIMITS, target=missing(10.5), last_seen=last, pose=Pose2D()))
    assert step.request is None
    assert step.command.angular_radps > 0.0


def test_follow_pursues_to_standoff_and_never_drives_into_the_target() -> None:
    follow = FollowBehavior(ControlSettings(standoff_m=0.8), LIMITS, target_lost_s=2.0)
    far = follow.step(ModeContext(1.0, LIMITS, target=seen(1.0, 0.0, 2.0), last_seen=Sighting(1.0, 0.0, 2.0)))
    assert far.command.linear_mps > 0.0
    near = follow.step(ModeContext(1.02, LIMITS, target=seen(1.02, 0.0, 0.6), last_seen=Sighting(1.02, 0.0, 0.6)))
    assert near.command.linear_mps <= 0.0


def test_follow_hands_back_to_detection_after_target_lost_s() -> None:
    follow = FollowBehavior(ControlSettings(), LIMITS, target_lost_s=2.0)
    last = Sighting(10.0, 0.1, 2.0)
    within = follow.step(ModeContext(11.9, LIMITS, target=missing(11.9), last_seen=last))
    assert within.request is None
    after = follow.step(ModeContext(12.1, LIMITS, target=missing(12.1), last_seen=last))
    assert after.request is not None and after.request.mode == "detection"
    assert "2.1 s" in after.request.cause
    assert after.command == VelocityCommand(0.0, 0.0)


def test_follow_uses_a_fresh_fused_estimate_when_it_does_not_see_the_target() -> None:
    follow = FollowBehavior(ControlSettings(), LIMITS, target_lost_s=2.0)
    last = Sighting(0.0, 0.0, 2.0)
    estimate = EstimateView(x_m=0.0, y_m=3.0, stamp_s=9.9)  # to the robot's left
    step = follow.step(ModeContext(10.0, LIMITS, target=missing(10.0), last_seen=last, pose=Pose2D(), estimate=estimate))
    assert step.request is None
    assert step.command.angular_radps > 0.0
    stale = EstimateView(x_m=0.0, y_m=3.0, stamp_s=5.0)
    step = FollowBehavior(ControlSettings(), LIMITS, target_lost_s=2.0).step(
        ModeContext(10.0, LIMITS, target=missing(10.0), last_seen=last, pose=Pose2D(), estimate=stale)
    )
    assert step.request is not None and step.request.mode == "detection"


def test_manual_commands_expire_and_are_limited() -> None:
    manual = ManualBehavior(expiry_s=0.5)
    cmd = ManualCommand(VelocityCommand(0.2, 0.5), stamp_s=1.0)
    assert as_tuple(manual.step(ModeContext(1.49, LIMITS, manual=cmd)).command) == pytest.approx((0.2, 0.5))
    assert as_tuple(manual.step(ModeContext(1.51, LIMITS, manual=cmd)).command) == pytest.approx((0.0, 0.0))
    fast = ManualCommand(VelocityCommand(5.0, 0.0), stamp_s=1.0)
    assert manual.step(ModeContext(1.1, LIMITS, manual=fast)).command.linear_mps == pytest.approx(LIMITS.max_wheel_speed_mps)


def test_manual_with_bumper_pressed_only_backs_off_and_cliff_allows_nothing() -> None:
    manual = ManualBehavior(expiry_s=0.5)
    bumper = SafetyState(bumper_center=True)
    forward = ManualCommand(VelocityCommand(0.2, 0.3), stamp_s=1.0)
    backward = ManualCommand(VelocityCommand(-0.1, 0.0), stamp_s=1.0)
    assert as_tuple(manual.step(ModeContext(1.1, LIMITS, manual=forward, safety=bumper)).command) == pytest.approx((0.0, 0.3))
    assert as_tuple(manual.step(ModeContext(1.1, LIMITS, manual=backward, safety=bumper)).command) == pytest.approx((-0.1, 0.0))
    cliff = SafetyState(cliff_left=True)
    assert as_tuple(manual.step(ModeContext(1.1, LIMITS, manual=backward, safety=cliff)).command) == pytest.approx((0.0, 0.0))
