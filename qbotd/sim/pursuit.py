"""Pursuit evaluation: the follow law against a moving ball, seen only through a noisy camera.

Each run places the robot at the origin and the ball (0.24 m, on the floor) in view at a random
range and bearing; the ball then moves at a fixed speed — straight, on a circle or as a random walk
(turn rate redrawn every 0.1 s, as the fake world's ``random_walk``).  The robot (``DiffDrive``
with the base's acceleration limits and seeded actuator noise) runs
:class:`qbotd.behaviors.pursuit.PursuitLaw` at the control rate on the latest camera observation.

Sensor: ``qbotd.world.sensor.GeometricSensor`` (rendering-free; the same detection rules and
geometry as vision on rendered frames) with the noise of :class:`SensorModel`: ±28.7° field of
view, 0.5–4 m depth range, ≈ 1 px centroid noise, Kinect v1 range noise, 2 % missed frames, 30 Hz,
40 ms latency.  The law also gets the sensor's obstacle report of every frame.  Nothing else about
the ball reaches the law.

Success: the true range (camera to ball centre, the quantity the law regulates) reaches
d_goal ± tol, and from ``settle_s`` later to the end of the run it never leaves that band.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from qbotd.behaviors.pursuit import PursuitGains, PursuitLaw
from qbotd.core.camera import CameraIntrinsics, CameraMount
from qbotd.core.geometry import Pose2D
from qbotd.core.observation import ObstacleReport, TargetObservation
from qbotd.core.robot import DriverLimits
from qbotd.world.kinematics import ActuatorNoise, DiffDrive
from qbotd.world.scene import Box, Scene, Sphere
from qbotd.world.sensor import GeometricSensor, SensorNoise

MOTIONS = ("straight", "circle", "random")
BALL_RADIUS_M = 0.12
WALK_STEP_S = 0.1

CAMERA_NOISE = SensorNoise(
    centroid_sigma_px=1.0,
    radius_sigma_px=0.5,
    range_sigma_m=0.003,
    range_sigma_per_m2=0.0019,
    miss_probability=0.02,
)
"""Centroid noise of a real blob detector (≈ 1 px), Kinect v1 axial range noise ≈ 1.9 mm·z²,
2 % missed frames; the 0.5–4 m depth range and the detection rules of ``GeometricSensor``."""


@dataclass(frozen=True, slots=True)
class SensorModel:
    """The camera as the follow law meets it: frame rate, vision latency, field of view, noise."""

    rate_hz: float = 30.0
    latency_s: float = 0.04
    """Capture to observation available (vision processing), s."""
    fov_half_deg: float | None = 28.7
    """Narrow the intrinsics to this half field of view (the Kinect v1's 57°); None = as configured."""
    noise: SensorNoise = CAMERA_NOISE

    def intrinsics(self, base: CameraIntrinsics) -> CameraIntrinsics:
        """``base`` with the focal length that gives ``fov_half_deg``."""
        if self.fov_half_deg is None:
            return base
        f = (0.5 * base.width_px) / math.tan(math.radians(self.fov_half_deg))
        return replace(base, fx_px=f, fy_px=f)


@dataclass(frozen=True, slots=True)
class PursuitScenario:
    """One run: where the ball starts (relative to the robot at the origin, heading 0) and how it moves."""

    motion: str = "straight"
    speed_mps: float = 0.5
    range_m: float = 2.5
    bearing_rad: float = 0.0
    heading_rad: float = 0.0
    """The ball's initial direction of travel (world frame)."""
    turn_radius_m: float = 1.5
    """Circle: radius of the ball's path (signed: > 0 counter-clockwise)."""
    walk_turn_std_radps: float = 1.0
    """Random walk: std of the turn rate, drawn afresh every ``WALK_STEP_S`` (as the fake world's
    ``random_walk`` motion)."""
    seed: int = 0

    def __post_init__(self) -> None:
        if self.motion not in MOTIONS:
            raise ValueError(f"motion must be one of {', '.join(MOTIONS)}, got {self.motion!r}")
        if not (0.0 <= self.speed_mps <= 0.7):
            raise ValueError(f"target speed must be in [0, 0.7] m/s, got {self.speed_mps}")

    @classmethod
    def random(cls, seed: int, motion: str | None = None, max_speed_mps: float = 0.5) -> PursuitScenario:
        """A seeded random start: ball 1.2–3.5 m away within ±20° of the camera axis."""
        rng = np.random.default_rng([seed, 0x9C7])
        return cls(
            motion=MOTIONS[seed % len(MOTIONS)] if motion is None else motion,
            speed_mps=float(rng.uniform(0.2, 1.0) * max_speed_mps),
            range_m=float(rng.uniform(1.2, 3.5)),
            bearing_rad=float(rng.uniform(-1, 1) * math.radians(20.0)),
            heading_rad=float(rng.uniform(-math.pi, math.pi)),
            turn_radius_m=float(rng.choice([-1.0, 1.0]) * rng.uniform(1.0, 2.5)),
            seed=seed,
        )


class BallMotion:
    """The ball's position on the floor, advanced in fixed steps."""

    def __init__(self, scenario: PursuitScenario, rng: np.random.Generator) -> None:
        self.s = scenario
        self.rng = rng
        self.x_m = scenario.range_m * math.cos(scenario.bearing_rad)
        self.y_m = scenario.range_m * math.sin(scenario.bearing_rad)
        self.heading_rad = scenario.heading_rad
        self.turn_radps = 0.0
        self.walk_clock_s = WALK_STEP_S

    def step(self, dt_s: float) -> None:
        s = self.s
        if s.motion == "circle":
            self.heading_rad += s.speed_mps / s.turn_radius_m * dt_s
        elif s.motion == "random":
            self.walk_clock_s += dt_s
            if self.walk_clock_s >= WALK_STEP_S:
                self.walk_clock_s -= WALK_STEP_S
                self.turn_radps = float(self.rng.normal(0.0, s.walk_turn_std_radps))
            self.heading_rad += self.turn_radps * dt_s
        self.x_m += s.speed_mps * math.cos(self.heading_rad) * dt_s
        self.y_m += s.speed_mps * math.sin(self.heading_rad) * dt_s


@dataclass(frozen=True, slots=True)
class PursuitResult:
    scenario: PursuitScenario
    t_s: np.ndarray
    range_m: np.ndarray
    """True camera-to-ball-centre distance, the quantity the law regulates."""
    robot_xy: np.ndarray
    ball_xy: np.ndarray
    linear_mps: np.ndarray
    angular_radps: np.ndarray
    seen_fraction: float
    time_to_reach_s: float | None
    success: bool
    hold_max_error_m: float | None


@dataclass(frozen=True, slots=True)
class PursuitSetup:
    """Everything shared by the runs of one evaluation."""

    gains: PursuitGains = field(default_factory=PursuitGains)
    limits: DriverLimits = field(default_factory=DriverLimits)
    intrinsics: CameraIntrinsics = field(default_factory=CameraIntrinsics)
    mount: CameraMount = field(default_factory=CameraMount)
    sensor: SensorModel = field(default_factory=SensorModel)
    actuator: ActuatorNoise = ActuatorNoise(speed_noise_std=0.02, slip_fraction=0.01)
    control_rate_hz: float = 50.0
    duration_s: float = 30.0
    tolerance_m: float = 0.1
    settle_s: float = 2.0
    odometry: bool = True
    """Give the law the base's measured forward speed (as the daemon does from odometry)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.control_rate_hz) and self.control_rate_hz > 0):
            raise ValueError(f"rate must be > 0 Hz, got {self.control_rate_hz}")
        if not (math.isfinite(self.sensor.rate_hz) and self.sensor.rate_hz > 0):
            raise ValueError(f"camera rate must be > 0 Hz, got {self.sensor.rate_hz}")
        if not (self.duration_s > 0):
            raise ValueError(f"duration must be > 0 s, got {self.duration_s}")


def run_pursuit(scenario: PursuitScenario, setup: PursuitSetup = PursuitSetup(), boxes: tuple[Box, ...] = ()) -> PursuitResult:
    """One closed-loop run; the law sees only the sensor's observations and obstacle reports."""
    rng = np.random.default_rng([scenario.seed, 0x5E45])
    dt = 1.0 / setup.control_rate_hz
    n = int(round(setup.duration_s * setup.control_rate_hz)) + 1
    drive = DiffDrive(setup.limits, Pose2D(), setup.actuator, seed=scenario.seed)
    ball = BallMotion(scenario, rng)
    law = PursuitLaw(setup.gains)
    mount = setup.mount
    sensor = GeometricSensor(
        setup.sensor.intrinsics(setup.intrinsics), mount, setup.sensor.noise, scenario.seed, robot_radius_m=setup.limits.robot_radius_m
    )
    frame_dt = 1.0 / setup.sensor.rate_hz
    next_frame_s = 0.0
    # (available at, observation, obstacles): frames in flight through vision, oldest first.
    pending: list[tuple[float, TargetObservation, ObstacleReport]] = []
    latest = TargetObservation.missing(0.0, "no frame yet")
    obstacles: ObstacleReport | None = None
    seen = frames = 0
    out = np.zeros((8, n))
    for k in range(n):
        t = k * dt
        pose = drive.pose
        while next_frame_s <= t + 1e-12:
            scene = Scene(spheres=(Sphere(ball.x_m, ball.y_m, BALL_RADIUS_M, BALL_RADIUS_M, (255, 200, 0), True),), boxes=boxes)
            camera = sensor.camera_pose(pose)
            obs = sensor.observe(scene, camera, next_frame_s)
            pending.append((next_frame_s + setup.sensor.latency_s, obs, sensor.obstacles(scene, camera, next_frame_s)))
            frames += 1
            seen += obs.detected
            next_frame_s += frame_dt
        while pending and pending[0][0] <= t + 1e-12:
            _, latest, obstacles = pending.pop(0)
        # The law runs on the latest observation, stamped with its capture time; a missing frame
        # carries the current time so the lost-target timers run.
        now = latest if latest.detected else TargetObservation.missing(t, latest.reason)
        command = law.step(now, obstacles, setup.limits, dt, drive.velocity()[0] if setup.odometry else None)
        drive.command_body(command.linear_mps, command.angular_radps)
        cx = pose.x_m + mount.forward_m * math.cos(pose.theta_rad)
        cy = pose.y_m + mount.forward_m * math.sin(pose.theta_rad)
        true_range = math.sqrt((ball.x_m - cx) ** 2 + (ball.y_m - cy) ** 2 + (BALL_RADIUS_M - mount.height_m) ** 2)
        out[:, k] = (t, true_range, pose.x_m, pose.y_m, ball.x_m, ball.y_m, command.linear_mps, command.angular_radps)
        drive.step(dt)
        ball.step(dt)
    t_s, rng_m = out[0], out[1]
    err = np.abs(rng_m - setup.gains.standoff_m)
    inside = np.nonzero(err <= setup.tolerance_m)[0]
    reach = float(t_s[inside[0]]) if len(inside) else None
    success, hold_max = False, None
    if reach is not None:
        hold = t_s >= reach + setup.settle_s
        if hold.any():
            hold_max = float(err[hold].max())
            success = hold_max <= setup.tolerance_m
    return PursuitResult(
        scenario, t_s, rng_m, out[2:4].T.copy(), out[4:6].T.copy(), out[6].copy(), out[7].copy(),
        seen / max(frames, 1), reach, success, hold_max,
    )


def evaluate(
    runs: int,
    setup: PursuitSetup = PursuitSetup(),
    first_seed: int = 0,
    motion: str | None = None,
    max_speed_mps: float = 0.5,
) -> dict[str, Any]:
    """``runs`` seeded random starts (seeds first_seed …); the JSON summary of ``qbotd pursuit``.

    ``by_speed_ratio`` groups runs by target speed / robot top speed (the interception metric).
    """
    if runs <= 0:
        raise ValueError(f"runs must be > 0, got {runs}")
    results = [run_pursuit(PursuitScenario.random(first_seed + i, motion, max_speed_mps), setup) for i in range(runs)]
    reach = [r.time_to_reach_s for r in results if r.time_to_reach_s is not None]
    by_motion: dict[str, dict[str, Any]] = {}
    for name in MOTIONS:
        group = [r for r in results if r.scenario.motion == name]
        if group:
            by_motion[name] = {"runs": len(group), "success_rate": sum(r.success for r in group) / len(group)}
    robot_max = min(setup.gains.max_linear_mps, setup.limits.max_wheel_speed_mps)
    by_speed: dict[str, dict[str, Any]] = {}
    for lo in (0.0, 0.25, 0.5, 0.75):
        group = [r for r in results if lo <= r.scenario.speed_mps / robot_max < lo + 0.25]
        if group:
            by_speed[f"{lo:.2f}-{lo + 0.25:.2f}"] = {"runs": len(group), "success_rate": sum(r.success for r in group) / len(group)}
    holds = [r.hold_max_error_m for r in results if r.hold_max_error_m is not None]
    return {
        "runs": runs,
        "first_seed": first_seed,
        "success_rate": sum(r.success for r in results) / runs,
        "reached_rate": len(reach) / runs,
        "time_to_reach_s": {
            "median": float(np.median(reach)) if reach else None,
            "p95": float(np.percentile(reach, 95)) if reach else None,
            "max": max(reach) if reach else None,
        },
        "hold_max_error_m": {"median": float(np.median(holds)) if holds else None, "max": max(holds) if holds else None},
        "by_motion": by_motion,
        "by_speed_ratio": by_speed,
        "robot_max_linear_mps": robot_max,
        "max_reverse_mps": setup.gains.max_reverse_mps,
        "max_target_speed_mps": max_speed_mps,
        "standoff_m": setup.gains.standoff_m,
        "tolerance_m": setup.tolerance_m,
        "settle_s": setup.settle_s,
        "duration_s": setup.duration_s,
        "seen_fraction_mean": float(np.mean([r.seen_fraction for r in results])),
        "failed_seeds": [r.scenario.seed for r in results if not r.success],
        "sensor": {
            "model": "qbotd.world.sensor.GeometricSensor",
            "rate_hz": setup.sensor.rate_hz,
            "latency_s": setup.sensor.latency_s,
            "fov_half_deg": setup.sensor.fov_half_deg,
            "centroid_sigma_px": setup.sensor.noise.centroid_sigma_px,
            "range_sigma_m": [setup.sensor.noise.range_sigma_m, setup.sensor.noise.range_sigma_per_m2],
            "range_m": [setup.sensor.noise.min_range_m, setup.sensor.noise.max_range_m],
            "miss_probability": setup.sensor.noise.miss_probability,
        },
    }
