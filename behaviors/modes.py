"""What each daemon mode does, as pure classes: a :class:`ModeContext` in, a :class:`Step` out.

No asyncio, no I/O, no clocks: the daemon passes the time (``now_s``, the event loop's clock) and
the latest perception, odometry and operator input; a behavior answers with a body velocity command
and, optionally, a request to change mode (with its cause).  The mode *machine* (which mode is
active, timeouts, safety) lives in ``qbotd.daemon``; this module is what the mode does while active,
so the daemon, ``qbotd sim`` and tests run exactly the same code.

Seed §4.3: detection rotates in place until a valid target is seen (→ follow); follow pursues the
target to a stand-off distance avoiding obstacles, its first motion taken from the bearing last seen
in detection, and hands back to detection when the target has not been seen for a couple of seconds;
recalibration is stationary; manual obeys operator commands that expire; stopped/fault hold still.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

from qbotd.behaviors.pursuit import PursuitGains, PursuitLaw
from qbotd.behaviors.settings import ControlSettings
from qbotd.behaviors.turn import turn_in_place
from qbotd.core.commands import STOP, VelocityCommand
from qbotd.core.geometry import Pose2D, wrap_angle
from qbotd.core.kinematics import limit_command
from qbotd.core.observation import ObstacleReport, TargetObservation
from qbotd.core.robot import DriverLimits, SafetyState
from qbotd.core.views import EstimateView


@dataclass(frozen=True, slots=True)
class ModeRequest:
    """A behavior (or the operator, or a timer) asks the machine to switch to ``mode``."""

    mode: str
    cause: str


@dataclass(frozen=True, slots=True)
class Step:
    """One control step's result: the command for the base and an optional mode change."""

    command: VelocityCommand = STOP
    request: ModeRequest | None = None


@dataclass(frozen=True, slots=True)
class ManualCommand:
    """An operator velocity command and when it arrived (loop clock, s)."""

    command: VelocityCommand
    stamp_s: float


@dataclass(frozen=True, slots=True)
class Sighting:
    """Where the target was last seen: bearing/range in the robot frame plus the pose at that time.

    With the pose (odometry) the bearing can be carried forward while the robot turns, so the first
    motion of follow (or a search in ``last_seen`` direction) points at where the target really is.
    """

    stamp_s: float
    bearing_rad: float
    range_m: float = math.nan
    pose: Pose2D | None = None

    def _in(self, pose: Pose2D) -> tuple[float, float] | None:
        """The sighted point in ``pose``'s body frame (None without a finite range or pose)."""
        if self.pose is None or not (math.isfinite(self.range_m) and self.range_m > 0.0):
            return None
        world = self.pose.to_world(self.range_m * math.cos(self.bearing_rad), self.range_m * math.sin(self.bearing_rad))
        return pose.to_body(*world)

    def bearing_from(self, pose: Pose2D | None) -> float:
        """The sighting's bearing seen from ``pose`` (rad, positive left)."""
        if pose is None or self.pose is None:
            return self.bearing_rad
        point = self._in(pose)
        if point is not None:
            return math.atan2(point[1], point[0])
        return wrap_angle(self.pose.theta_rad + self.bearing_rad - pose.theta_rad)

    def range_from(self, pose: Pose2D | None) -> float:
        """The sighting's range seen from ``pose`` (m; NaN when depth gave none)."""
        point = self._in(pose) if pose is not None else None
        return self.range_m if point is None else math.hypot(*point)


class TargetMemory:
    """Remembers the last detection across modes (detection → follow → detection)."""

    def __init__(self) -> None:
        self.last: Sighting | None = None

    def observe(self, target: TargetObservation, pose: Pose2D | None) -> None:
        """Record ``target`` if it was detected with a finite bearing."""
        if target.detected and math.isfinite(target.bearing_rad):
            self.last = Sighting(target.stamp_s, target.bearing_rad, target.range_m, pose)

    def age_s(self, now_s: float) -> float:
        """Seconds since the last sighting (inf when never seen)."""
        return math.inf if self.last is None else now_s - self.last.stamp_s


@dataclass(frozen=True, slots=True)
class ModeContext:
    """Everything a behavior may look at in one step.  Times on the daemon's (loop) clock."""

    now_s: float
    limits: DriverLimits
    target: TargetObservation | None = None
    """The latest observation (detected or not); ``None`` before the first processed frame."""
    obstacles: ObstacleReport | None = None
    pose: Pose2D | None = None
    measured_linear_mps: float | None = None
    """The base's measured forward speed (odometry), for the pursuit law's feed-forward."""
    last_seen: Sighting | None = None
    estimate: EstimateView | None = None
    """The fleet's fused target estimate, re-stamped on the loop clock; ``None`` without a fleet."""
    manual: ManualCommand | None = None
    safety: SafetyState = field(default_factory=SafetyState)
    extras: Mapping[str, object] = field(default_factory=dict)
    """Inputs an extension supplies (``Daemon.context_sources``), e.g. the fleet's peer views."""


class Behavior(Protocol):
    """What a mode does each control step.  Pure: no I/O, no clock reads."""

    def step(self, ctx: ModeContext) -> Step: ...


class StoppedBehavior:
    """Hold still (stopped, fault, startup, recalibration)."""

    def step(self, ctx: ModeContext) -> Step:
        return Step(STOP)


def _fresh_detection(ctx: ModeContext, max_age_s: float) -> TargetObservation | None:
    target = ctx.target
    if target is None or not target.detected or not math.isfinite(target.bearing_rad):
        return None
    return target if ctx.now_s - target.stamp_s <= max_age_s else None


class DetectionBehavior:
    """Rotate in place until a valid target is seen, then request follow.

    A target is valid after ``confirm_frames`` consecutive frames with a detection (one spurious
    blob does not start a pursuit).  The search turns at ``search_rate_radps`` counter-clockwise,
    clockwise, or toward the side the target was last seen (``search_direction = "last_seen"``,
    counter-clockwise when it was never seen); while a candidate is being confirmed the robot turns
    toward it with the seed's turn-in-place law.  The 60 s search timeout is the machine's job.
    """

    def __init__(self, control: ControlSettings, *, confirm_frames: int = 2, fresh_s: float = 0.5) -> None:
        self._control = control
        self._confirm = max(1, confirm_frames)
        self._fresh_s = fresh_s
        self._seen = 0
        self._last_stamp = -math.inf

    def retune(self, control: ControlSettings) -> None:
        """Live parameters: new gains and search rate from the next step on."""
        self._control = control

    def _search_sign(self, ctx: ModeContext) -> float:
        direction = self._control.search_direction
        if direction == "cw":
            return -1.0
        if direction == "last_seen" and ctx.last_seen is not None:
            return -1.0 if ctx.last_seen.bearing_from(ctx.pose) < 0.0 else 1.0
        return 1.0

    def step(self, ctx: ModeContext) -> Step:
        target = _fresh_detection(ctx, self._fresh_s)
        if ctx.target is not None and ctx.target.stamp_s > self._last_stamp:
            self._last_stamp = ctx.target.stamp_s
            self._seen = self._seen + 1 if target is not None else 0
        if target is None:
            return Step(VelocityCommand(0.0, self._search_sign(ctx) * self._control.search_rate_radps))
        command = turn_in_place(target.bearing_rad, self._control.turn_gain, ctx.limits).command
        if self._seen >= self._confirm:
            cause = f"target seen at bearing {math.degrees(target.bearing_rad):.1f} deg"
            return Step(command, ModeRequest("follow", cause))
        return Step(command)


class FollowBehavior:
    """Pursue the target to the stand-off distance, avoiding obstacles; hand back when it is lost.

    The pursuit law (:class:`qbotd.behaviors.pursuit.PursuitLaw`: ω = K_ω·bearing,
    v = K_v (d − d_goal) clamped, obstacle-aware) runs on every new observation.  It is reset on
    entry with the bearing last seen in detection, carried forward by odometry, so the first
    motion (and the search side while the target is briefly out of view) uses it.  When the robot
    has not seen the target itself for longer than the law's coasting time but a fresh fused
    estimate from the fleet exists, the law runs on the estimate instead.  After ``target_lost_s``
    without a sighting (own or fused) it requests detection.
    """

    def __init__(
        self,
        control: ControlSettings,
        limits: DriverLimits,
        *,
        target_lost_s: float,
        estimate_max_age_s: float = 1.0,
    ) -> None:
        self._law = PursuitLaw(PursuitGains.from_settings(control))
        self._lost_s = target_lost_s
        self._estimate_age_s = estimate_max_age_s
        self._last_step_s: float | None = None
        self._last_estimate_s = -math.inf

    def retune(self, control: ControlSettings) -> None:
        """Live parameters: the pursuit law keeps its filters and takes the new gains."""
        self._law.gains = PursuitGains.from_settings(control)

    def _estimate_view(self, ctx: ModeContext) -> TargetObservation | None:
        est, pose = ctx.estimate, ctx.pose
        if est is None or pose is None or ctx.now_s - est.stamp_s > self._estimate_age_s:
            return None
        bx, by = pose.to_body(est.x_m, est.y_m)
        return TargetObservation(
            True, est.stamp_s, bearing_rad=math.atan2(by, bx), range_m=math.hypot(bx, by), x_m=bx, y_m=by,
            confidence=1.0, reason="fused estimate",
        )

    def step(self, ctx: ModeContext) -> Step:
        if self._last_step_s is None:
            seen = ctx.last_seen
            self._law.reset(seen.bearing_from(ctx.pose) if seen is not None else 0.0)
        dt = 0.0 if self._last_step_s is None else ctx.now_s - self._last_step_s
        self._last_step_s = ctx.now_s
        own_age = math.inf if ctx.last_seen is None else ctx.now_s - ctx.last_seen.stamp_s
        observation = ctx.target
        if own_age > self._law.gains.coast_s:
            fused = self._estimate_view(ctx)
            if fused is not None:
                observation = fused
                self._last_estimate_s = fused.stamp_s
        if min(own_age, ctx.now_s - self._last_estimate_s) > self._lost_s:
            cause = f"target not seen for {own_age:.1f} s" if math.isfinite(own_age) else "target never seen"
            return Step(STOP, ModeRequest("detection", cause))
        if observation is None:
            return Step(STOP)
        return Step(
            self._law.step(observation, ctx.obstacles, ctx.limits, dt, measured_linear_mps=ctx.measured_linear_mps)
        )


class ManualBehavior:
    """Drive as the operator says; a command older than ``expiry_s`` stops the wheels.

    Commands are limited to the base's limits (curvature kept).  While a bumper is pressed only
    reversing is allowed, so the operator can back off an obstacle; a cliff or wheel drop allows
    nothing.
    """

    def __init__(self, expiry_s: float) -> None:
        self._expiry_s = expiry_s

    def step(self, ctx: ModeContext) -> Step:
        manual = ctx.manual
        if manual is None or ctx.now_s - manual.stamp_s > self._expiry_s:
            return Step(STOP)
        command = limit_command(manual.command, ctx.limits).command
        active = ctx.safety.active()
        if any(not name.startswith("bumper") for name in active):
            return Step(STOP)
        if active and command.linear_mps > 0.0:
            command = VelocityCommand(0.0, command.angular_radps)
        return Step(command)
