"""Vision-based pursuit to a stand-off distance (Freda & Oriolo, seed eq. 1–2), obstacle-aware.

Per camera observation of the target (bearing β = −atan(ξx/f), range d):

* heading:  ω = K_ω·β  (= −K_ω atan(ξx/f), seed eq. 1).  (A bearing-rate feed-forward was tried
  and dropped: with 40 ms of vision latency it destabilised the loop);
* speed:    v = v_ff + c(d − d_goal), clamped to [−v_rev, v_max]; never forward because of the
  error term once d < d_goal, so the robot does not drive into the target.  c is the square-root
  law :func:`closing_speed`: K_v e near the goal, the braking curve √(2a·…) beyond it, so the
  deceleration it asks for never exceeds a share of the base's acceleration limit (the plain
  K_v e overshot on targets coming at the robot).  v_ff is the target's own speed along the line
  of sight, from a Kalman filter on (range, speed) with ḋ = s − v̄ cos β (v̄ the robot's mean
  odometry speed since the last frame) and the Kinect's range noise; it is used only when the
  caller passes the odometry speed.  Without it a target that runs away at speed s would be
  followed at d_goal + s/K_v.  With ``max_reverse_mps`` = 0 (the seed's law) v_ff ≥ 0 and
  v ≥ 0: the robot never backs up, so it cannot hold the stand-off against a target that comes
  at it; with v_rev > 0 it backs away at up to v_rev.  In the depth camera's blind zone
  (< 0.5 m) the range comes from the blob's apparent size, scaled by what depth read before;
* turning has priority at the wheels: v ≤ v_max_wheel − |ω| b/2, so the target stays in view;
* obstacles (``ObstacleReport``): forward speed scales linearly from 1 at ``obstacle_slow_m`` to
  0 at ``obstacle_stop_m``; when the sector toward the target is blocked inside the slow-down range,
  the robot steers toward the free sector nearest the target's bearing instead; with no free sector
  it only turns.  A sector counts only if the robot's whole width fits through it.  Depth that is
  mostly missing (``valid_fraction`` < ``min_valid_fraction``) stops
  forward motion: unsure means do not drive.  An obstacle at the target's own range and bearing is
  the target itself and is ignored.  The nearest corridor obstacle point is remembered
  (:class:`ObstacleMemory`, moved with the robot's motion, so it survives the Kinect's < 0.5 m blind
  zone) and passed on one side, chosen once and kept until the point is behind: the heading keeps
  it at least the robot's half-width + ``side_margin_m`` off the path, and forward speed is scaled
  by cos(heading) so the robot turns before it drives.
* target not seen: the last command is held for ``coast_s`` (single dropped frames), then the robot
  turns in place toward the side it was last seen at ``search_rate_radps``.  Range missing (no
  depth): the range is predicted from the last reading for ``range_hold_s``, then v = 0.

All state is time-stamped by the observations (``stamp_s``), so calling :meth:`PursuitLaw.step` at
the control rate with a latest-value observation does not double-count a frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from qbotd.behaviors.settings import ControlSettings
from qbotd.core.commands import STOP, VelocityCommand
from qbotd.core.kinematics import limit_command, max_linear_for_turn
from qbotd.core.observation import ObstacleReport, TargetObservation
from qbotd.core.robot import DriverLimits


@dataclass(frozen=True, slots=True)
class PursuitGains:
    """Gains and set-points of the pursuit law (SI units)."""

    k_omega: float = 2.0
    k_v: float = 1.2
    standoff_m: float = 0.8
    max_linear_mps: float = 0.5
    obstacle_stop_m: float = 0.35
    obstacle_slow_m: float = 0.9
    search_rate_radps: float = 0.6
    feedforward: bool = True
    rate_filter: float = 0.3
    """Weight of a new range-rate sample in its low-pass filter (0–1]."""
    coast_s: float = 0.25
    range_hold_s: float = 1.0
    min_valid_fraction: float = 0.0
    """Stop forward motion when fewer depth pixels than this share read (a blinded camera).  Off
    by default: open space above the floor already reads ≈ 0.5, and a close ball reads < 0.1 in
    the geometric sensor, so any fixed threshold would stop the follower at the stand-off."""
    side_margin_m: float = 0.08
    """Clearance kept beside the robot's radius when passing an obstacle, m."""
    max_reverse_mps: float = 0.0
    """Largest backing-away speed when the target comes closer than the stand-off (0 = never
    reverse: v is clamped at zero, the seed-faithful law)."""
    range_filter: str = "kalman"
    """How the target's line-of-sight speed is estimated: "kalman" (range + speed, noise-aware,
    :meth:`PursuitLaw._filter_range`) or "lowpass" (frame-to-frame rate, weight ``rate_filter``)."""
    target_accel_psd: float = 0.25
    """Kalman process noise: spectral density of the target's line-of-sight acceleration, m²/s³."""
    range_sigma_m: float = 0.003
    range_sigma_per_m2: float = 0.0019
    """Range noise model σ = range_sigma_m + range_sigma_per_m2·d² (Kinect v1 axial noise), m."""
    brake_fraction: float = 0.8
    """Share of the base's linear acceleration limit the speed law may plan to brake with
    (:func:`closing_speed`); 0 = the plain proportional law K_v (d − d_goal)."""

    def __post_init__(self) -> None:
        for name in ("k_omega", "k_v", "standoff_m", "max_linear_mps", "search_rate_radps", "coast_s", "range_hold_s", "max_reverse_mps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value}")
        if self.range_filter not in ("kalman", "lowpass"):
            raise ValueError(f"range_filter must be 'kalman' or 'lowpass', got {self.range_filter!r}")
        for name in ("target_accel_psd", "range_sigma_m", "range_sigma_per_m2"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0.0):
                raise ValueError(f"{name} must be a finite number > 0, got {getattr(self, name)}")
        if not (0.0 <= self.brake_fraction <= 1.0):
            raise ValueError(f"brake_fraction must be in [0, 1], got {self.brake_fraction}")
        if not (0.0 < self.rate_filter <= 1.0):
            raise ValueError(f"rate_filter must be in (0, 1], got {self.rate_filter}")
        if not (0.0 <= self.obstacle_stop_m <= self.obstacle_slow_m):
            raise ValueError(
                f"obstacle_stop_m must be in [0, obstacle_slow_m = {self.obstacle_slow_m}], got {self.obstacle_stop_m}"
            )

    @classmethod
    def from_settings(cls, settings: ControlSettings) -> PursuitGains:
        return cls(
            k_omega=settings.k_omega,
            k_v=settings.k_v,
            standoff_m=settings.standoff_m,
            max_linear_mps=settings.max_linear_mps,
            obstacle_stop_m=settings.obstacle_stop_m,
            obstacle_slow_m=settings.obstacle_slow_m,
            search_rate_radps=settings.search_rate_radps,
            feedforward=settings.pursuit_feedforward,
            max_reverse_mps=settings.pursuit_max_reverse_mps,
            rate_filter=settings.pursuit_rate_filter,
            range_filter=settings.pursuit_range_filter,
            brake_fraction=settings.pursuit_brake_fraction,
        )


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def closing_speed(error_m: float, k_v: float, brake_mps2: float) -> float:
    """The speed to close a range error at: K_v·e near the goal, the braking curve beyond it.

    The square-root law: v = K_v e for |e| ≤ a/K_v², v = sign(e)·√(2a(|e| − a/(2K_v²))) beyond
    (value and slope continuous at the junction).  The proportional law alone asks for a
    deceleration K_v·v, more than the base has (0.5 m/s²) once v > a/K_v; on the braking branch
    the closing speed falls at exactly a as e shrinks, so a fast approach stops at the stand-off
    instead of overshooting it.  ``brake_mps2`` ≤ 0 gives the plain K_v·e.
    """
    linear = k_v * error_m
    if brake_mps2 <= 0.0 or k_v <= 0.0:
        return linear
    knee = brake_mps2 / (k_v * k_v)
    if abs(error_m) <= knee:
        return linear
    return math.copysign(math.sqrt(2.0 * brake_mps2 * (abs(error_m) - 0.5 * knee)), error_m)


def obstacle_speed_scale(nearest_m: float, stop_m: float, slow_m: float) -> float:
    """1 beyond ``slow_m``, 0 inside ``stop_m``, linear between (NaN → 0)."""
    if math.isnan(nearest_m) or nearest_m <= stop_m:
        return 0.0
    if nearest_m >= slow_m:
        return 1.0
    return (nearest_m - stop_m) / (slow_m - stop_m)


def free_heading(obstacles: ObstacleReport, target_bearing_rad: float, half_width_m: float = 0.0) -> float | None:
    """The bearing to steer at: the target's own when the way there is clear, else the clear sector
    centre nearest to it; None when no heading is clear.

    A heading is clear when every sector within ±(atan(half_width / sector_range) + half a sector)
    of it is free, i.e. the robot's whole width fits, not just its centre line.  Without a sector
    list the target's bearing is kept.
    """
    bearings, free = obstacles.sector_bearings_rad, obstacles.sectors_free
    if not bearings or len(bearings) != len(free):
        return target_bearing_rad
    step = abs(bearings[0] - bearings[-1]) / max(len(bearings) - 1, 1)
    reach = obstacles.sector_range_m if obstacles.sector_range_m > 0 else 1.0
    span = math.atan2(half_width_m, reach) + 0.5 * step

    def clear(heading: float) -> bool:
        return all(ok for b, ok in zip(bearings, free) if abs(b - heading) <= span)

    if clear(target_bearing_rad):
        return target_bearing_rad
    candidates = [b for b in bearings if clear(b)]
    if not candidates:
        return None
    return min(candidates, key=lambda b: abs(b - target_bearing_rad))


class ObstacleMemory:
    """Carries a close obstacle through the depth camera's blind zone.

    The Kinect reads nothing nearer than ~0.5 m, so an obstacle the robot approaches vanishes from
    the report just before it matters.  The nearest obstacle point of the last report that had one
    is kept in the robot frame and moved with the robot's own motion; while it is within
    ``keep_m`` and not yet behind the robot, an empty report is replaced by one built from it
    (corridor distance if it is still in the corridor, the sector it lies in blocked).
    """

    def __init__(self, keep_m: float = 0.9) -> None:
        self.keep_m = keep_m
        self.point: tuple[float, float] | None = None

    def advance(self, linear_mps: float, angular_radps: float, dt_s: float) -> None:
        """Move the remembered point by the robot's motion over one control period."""
        if self.point is None or not (_finite(linear_mps, angular_radps, dt_s) and dt_s > 0):
            return
        x, y = self.point[0] - linear_mps * dt_s, self.point[1]
        c, s = math.cos(angular_radps * dt_s), math.sin(angular_radps * dt_s)
        self.point = (c * x + s * y, -s * x + c * y)

    def update(self, report: ObstacleReport, half_width_m: float) -> ObstacleReport:
        """The report to act on: ``report``, or one built from the remembered point when blind."""
        if math.isfinite(report.nearest_m):
            b = report.nearest_bearing_rad
            self.point = (report.nearest_m, report.nearest_m * math.tan(b))
            return report
        if self.point is None:
            return report
        x, y = self.point
        if x < -half_width_m or math.hypot(x, y) > self.keep_m:
            self.point = None
            return report
        bearing = math.atan2(y, x)
        bearings = report.sector_bearings_rad
        step = abs(bearings[0] - bearings[-1]) / max(len(bearings) - 1, 1) if bearings else 0.0
        free = tuple(ok and abs(sb - bearing) > 0.5 * step for sb, ok in zip(bearings, report.sectors_free))
        in_corridor = x > 0.0 and abs(y) <= half_width_m
        return replace(
            report,
            nearest_m=x if in_corridor else math.inf,
            nearest_bearing_rad=bearing if in_corridor else 0.0,
            sectors_free=free,
        )


class PursuitLaw:
    """The follow mode's law: observation (+ obstacles) in, velocity command out.  No I/O."""

    def __init__(self, gains: PursuitGains = PursuitGains()) -> None:
        self.gains = gains
        self.reset()

    def reset(self, last_bearing_rad: float = 0.0) -> None:
        """Forget the target (start of a follow episode).  ``last_bearing_rad``: where detection saw it."""
        self.last_bearing_rad = last_bearing_rad if math.isfinite(last_bearing_rad) else 0.0
        self.last_seen_s = math.nan
        self.last_range_m = math.nan
        self.last_range_s = math.nan
        self.range_rate_mps = 0.0
        self.target_speed_mps = 0.0
        self._kf_x = (math.nan, 0.0)
        self._kf_p = (0.0, 0.0, 0.0)
        self.size_range_px_m = math.nan
        """Range × apparent radius (m·px), learnt while depth reads: the blind-zone fallback."""
        self.last_command = STOP
        self._own_speed_sum = 0.0
        self._own_speed_n = 0
        self.memory = ObstacleMemory()
        self._measured = False
        self.pass_side = 0
        """−1: passing the remembered obstacle on its right, +1 on its left, 0: none."""

    def step(
        self,
        observation: TargetObservation,
        obstacles: ObstacleReport | None,
        limits: DriverLimits,
        dt_s: float,
        measured_linear_mps: float | None = None,
    ) -> VelocityCommand:
        """The command to hold until the next control tick (saturated to ``limits``, always finite).

        ``measured_linear_mps``: the base's forward speed from odometry.  The range-rate
        feed-forward needs it and is skipped without it: estimated from the commands instead,
        which the base follows only within its acceleration limit, it closes a positive loop
        (v chatters by ±0.45 m/s in front of a still ball).
        """
        self._measured = measured_linear_mps is not None and math.isfinite(measured_linear_mps)
        own = measured_linear_mps if measured_linear_mps is not None and self._measured else self.last_command.linear_mps
        if math.isfinite(own):
            self._own_speed_sum += own
            self._own_speed_n += 1
            self.memory.advance(own, self.last_command.angular_radps, dt_s)
        if obstacles is not None:
            obstacles = self.memory.update(obstacles, limits.robot_radius_m + self.gains.side_margin_m)
        try:
            command = self._command(observation, obstacles, limits)
        except (ArithmeticError, ValueError):
            command = STOP  # absurd input overflowed the maths: stop, never raise
        command = limit_command(command, limits).command
        self.last_command = command
        return command

    def _command(self, obs: TargetObservation, obstacles: ObstacleReport | None, limits: DriverLimits) -> VelocityCommand:
        g = self.gains
        if not (obs.detected and _finite(obs.bearing_rad, obs.stamp_s)):
            return self._lost(obs.stamp_s)
        bearing = obs.bearing_rad
        fresh = not (obs.stamp_s == self.last_seen_s)
        self.last_seen_s, self.last_bearing_rad = obs.stamp_s, bearing
        range_m = self._range(obs, fresh)
        cap = limits.max_angular_speed_radps
        omega = max(-cap, min(cap, g.k_omega * bearing))
        if math.isnan(range_m):
            linear = 0.0
        else:
            ff = self.target_speed_mps if g.feedforward and self._measured else 0.0
            if g.max_reverse_mps == 0.0:
                ff = max(0.0, ff)
            brake = g.brake_fraction * limits.max_linear_accel_mps2
            linear = ff + closing_speed(range_m - g.standoff_m, g.k_v, brake)
            if range_m <= g.standoff_m:
                linear = min(linear, max(0.0, ff))
        if obstacles is not None:
            linear, omega = self._avoid(obstacles, range_m, bearing, linear, omega, limits)
            if obstacles.valid_fraction < g.min_valid_fraction:
                linear = 0.0  # blinded depth: turning in place is still safe, driving is not
        omega = max(-cap, min(cap, omega))
        wheel_room = max_linear_for_turn(omega, limits)
        linear = max(-min(g.max_reverse_mps, wheel_room), min(linear, g.max_linear_mps, wheel_room))
        return VelocityCommand(linear, omega)

    def _range(self, obs: TargetObservation, fresh: bool) -> float:
        """Measured range, or the prediction from the last one while it is recent; updates ḋ."""
        g = self.gains
        range_m = self._sized_range(obs, fresh)
        if math.isfinite(range_m) and range_m > 0.0:
            if fresh and g.range_filter == "kalman":
                if not (0.0 < obs.stamp_s - self.last_range_s < 0.5):
                    self.range_rate_mps = self.target_speed_mps = 0.0
                self._filter_range(range_m, obs.stamp_s, obs.bearing_rad)
            elif fresh and math.isfinite(self.last_range_m):
                dt = obs.stamp_s - self.last_range_s
                if 0.0 < dt < 0.5:
                    rate = (range_m - self.last_range_m) / dt
                    self.range_rate_mps += g.rate_filter * (rate - self.range_rate_mps)
                    # The target's own speed along the line of sight (> 0 receding): the range
                    # rate plus our mean forward speed over the same frame interval.
                    own = self._own_speed_sum / self._own_speed_n if self._own_speed_n else 0.0
                    sample = rate + own * math.cos(obs.bearing_rad)
                    self.target_speed_mps += g.rate_filter * (sample - self.target_speed_mps)
                elif dt >= 0.5:
                    self.range_rate_mps = self.target_speed_mps = 0.0
            if fresh:
                self.last_range_m, self.last_range_s = range_m, obs.stamp_s
                self._own_speed_sum, self._own_speed_n = 0.0, 0
            return range_m
        age = obs.stamp_s - self.last_range_s
        if math.isfinite(age) and 0.0 <= age <= g.range_hold_s:
            return self.last_range_m + self.range_rate_mps * age
        return math.nan

    def _filter_range(self, range_m: float, stamp_s: float, bearing_rad: float) -> None:
        """One Kalman step of the state (d, s): range and the target's own speed along the line of
        sight (> 0 receding).  Model ḋ = s − v̄ cos β (v̄ our mean odometry speed since the last
        frame), ṡ = white acceleration of density ``target_accel_psd``; measurement d with the Kinect
        v1 noise σ = σ0 + σ2 d² — so at 3.5 m (σ ≈ 26 mm, a frame-to-frame rate of ±1 m/s) the speed
        estimate leans on the model and at 0.8 m (σ ≈ 4 mm) on the measurements."""
        g = self.gains
        dt = stamp_s - self.last_range_s
        own = self._own_speed_sum / self._own_speed_n if self._own_speed_n else 0.0
        sigma = g.range_sigma_m + g.range_sigma_per_m2 * range_m * range_m
        if not (math.isfinite(self.last_range_m) and 0.0 < dt < 0.5):
            self._kf_x = (range_m, 0.0)
            self._kf_p = (sigma * sigma, 0.0, 0.5**2)
            return
        d, s = self._kf_x
        p00, p01, p11 = self._kf_p
        d += (s - own * math.cos(bearing_rad)) * dt
        q = g.target_accel_psd
        p00 += dt * (2.0 * p01 + dt * p11) + q * dt**3 / 3.0
        p01 += dt * p11 + q * dt * dt / 2.0
        p11 += q * dt
        innovation_var = p00 + sigma * sigma
        k0, k1 = p00 / innovation_var, p01 / innovation_var
        innovation = range_m - d
        self._kf_x = (d + k0 * innovation, s + k1 * innovation)
        self._kf_p = ((1.0 - k0) * p00, (1.0 - k0) * p01, p11 - k1 * p01)
        self.target_speed_mps = self._kf_x[1]
        self.range_rate_mps = self.target_speed_mps - own * math.cos(bearing_rad)

    def _sized_range(self, obs: TargetObservation, fresh: bool) -> float:
        """The depth range, or — when depth has none (the Kinect reads nothing nearer than
        ≈ 0.5 m) — the range from the blob's apparent size, d ≈ c / radius_px, with c = d·radius_px
        learnt (low-pass) from the frames that had both.  Vision only, no assumed ball size."""
        depth_ok = math.isfinite(obs.range_m) and obs.range_m > 0.0
        radius_ok = math.isfinite(obs.radius_px) and obs.radius_px > 0.0
        if depth_ok:
            if radius_ok and fresh:
                sample = obs.range_m * obs.radius_px
                self.size_range_px_m = sample if math.isnan(self.size_range_px_m) else self.size_range_px_m + 0.1 * (sample - self.size_range_px_m)
            return obs.range_m
        if radius_ok and math.isfinite(self.size_range_px_m):
            return self.size_range_px_m / obs.radius_px
        return math.nan

    def _lost(self, stamp_s: float) -> VelocityCommand:
        g = self.gains
        age = stamp_s - self.last_seen_s
        if math.isfinite(age) and 0.0 <= age <= g.coast_s:
            return self.last_command
        return VelocityCommand(0.0, math.copysign(g.search_rate_radps, self.last_bearing_rad or 1.0))

    def _avoid(
        self,
        obstacles: ObstacleReport,
        range_m: float,
        bearing: float,
        linear: float,
        omega: float,
        limits: DriverLimits,
    ) -> tuple[float, float]:
        g = self.gains
        nearest = obstacles.nearest_m
        is_target = (
            math.isfinite(range_m)
            and abs(nearest - range_m) < 0.25
            and abs(obstacles.nearest_bearing_rad - bearing) < 0.2
        )
        if is_target:
            self.memory.point = None
            return linear, omega
        heading = bearing
        if nearest < g.obstacle_slow_m:
            free = free_heading(obstacles, bearing, limits.robot_radius_m)
            if free is None:
                return 0.0, omega
            heading = free
        half_width = limits.robot_radius_m + g.side_margin_m
        point = self.memory.point
        if point is None or point[0] < -half_width or math.hypot(*point) > self.memory.keep_m:
            self.pass_side = 0
            point = None
        else:
            # Pass the remembered point on one side (chosen once, kept until it is behind), with
            # the heading keeping it the robot's half-width (+ margin) off the path.
            side_bearing = math.atan2(point[1], point[0])
            distance = max(math.hypot(*point), 1e-3)
            clearance = math.asin(min(1.0, (half_width + 0.02) / distance))
            if self.pass_side == 0:
                self.pass_side = -1 if side_bearing >= heading else 1
            heading = min(heading, side_bearing - clearance) if self.pass_side < 0 else max(heading, side_bearing + clearance)
            if abs(distance * math.sin(side_bearing)) >= half_width:
                nearest = math.inf  # already turned far enough: the point is off our current path
        scale = obstacle_speed_scale(nearest, g.obstacle_stop_m, g.obstacle_slow_m)
        if scale < 1.0 or point is not None:
            linear = min(linear, g.max_linear_mps) * scale * max(0.0, math.cos(heading))
        return linear, g.k_omega * heading
