"""The fleet's shared target estimate: a constant-velocity Kalman filter in the world frame.

Every robot runs the same filter on the same inputs: its own observations and the observations
its peers publish (raw observations, never peers' estimates — observations have independent
noise, estimates share it, so fusing estimates would count the same measurement twice).  Inputs
arrive late and out of order (mesh latency, different frame times); a measurement stamped
``t_m`` earlier than the filter's time ``t_f`` is applied through the retrodicted model

    z = H x(t_m) + r ≈ [I₂  −Δ I₂] x(t_f) + r + w_Δ,     Δ = t_f − t_m,

with the process noise accumulated over Δ added to R (a one-step out-of-sequence update; exact for
a noiseless constant-velocity target, slightly conservative otherwise).  Measurements older than
``max_lag_s`` are ignored, innovations beyond the χ² gate are rejected (a reset follows after
``reset_after`` consecutive rejections, so a filter locked onto garbage recovers).

Pure: no clocks of its own, no I/O.  Times are seconds on the fleet clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from qbotd.geometry import Pose2D
from qbotd.perception.observation import TargetObservation

Matrix = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class ObservationNoise:
    """1-σ noise of one target observation in the robot frame (range grows with distance²)."""

    range_std_m: float = 0.01
    range_std_per_m2: float = 0.006
    bearing_std_rad: float = 0.006
    pose_std_m: float = 0.005
    """Uncertainty of the observer's own position in the shared frame."""
    half_fov_rad: float = 0.5475
    """Half the camera's horizontal field of view (Kinect: atan(320/525))."""
    target_radius_m: float = 0.12
    """A detection whose ball would reach past the image border is not used: the border cuts
    the disc, and its centroid, radius and depth are biased by up to the ball's radius."""
    timing_s: float = 0.02
    """Frame-to-pose timing uncertainty: while turning at ω the bearing is off by up to ω·this."""
    camera_forward_m: float = 0.10
    """The camera sits this far ahead of the robot centre (``CameraMount.forward_m``): the image
    border is a bearing from the camera, not from the centre (from the centre it looks ~3°
    narrower at 1 m, and cut discs got through)."""
    border_margin_rad: float = 0.035
    """Keep the disc this far inside the border: blur and the centroid of a disc just touching it
    are already biased."""


@dataclass(frozen=True, slots=True)
class WorldObservation:
    """A target position in the world frame with its 2×2 covariance (m²)."""

    stamp_s: float
    x_m: float
    y_m: float
    var_xx_m2: float
    var_xy_m2: float
    var_yy_m2: float
    source: str = ""

    def covariance(self) -> Matrix:
        return np.array([[self.var_xx_m2, self.var_xy_m2], [self.var_xy_m2, self.var_yy_m2]])


def observation_in_world(
    pose: Pose2D,
    obs: TargetObservation,
    noise: ObservationNoise = ObservationNoise(),
    source: str = "",
    angular_radps: float = 0.0,
) -> WorldObservation | None:
    """Map a detection in the robot frame to the world frame with a polar-noise covariance.

    Cross-range uncertainty grows with the robot's turn rate (the pose and the frame are not
    taken at exactly the same instant).  ``None`` when nothing usable was detected: no
    detection, no range, or a ball cut by the image border.
    """
    if not obs.detected or not (math.isfinite(obs.x_m) and math.isfinite(obs.y_m)):
        return None
    wx, wy = pose.to_world(obs.x_m, obs.y_m)
    rng = math.hypot(obs.x_m, obs.y_m)
    sr = noise.range_std_m + noise.range_std_per_m2 * rng * rng
    cam_x = obs.x_m - noise.camera_forward_m
    cam_rng = math.hypot(cam_x, obs.y_m)
    reach = abs(math.atan2(obs.y_m, cam_x)) + math.atan2(noise.target_radius_m, max(cam_rng, 1e-3))
    if reach > noise.half_fov_rad - noise.border_margin_rad:
        return None
    st = noise.bearing_std_rad * max(rng, 0.1) + abs(angular_radps) * noise.timing_s * rng
    phi = pose.theta_rad + math.atan2(obs.y_m, obs.x_m)
    c, s = math.cos(phi), math.sin(phi)
    rot = np.array([[c, -s], [s, c]])
    cov = rot @ np.diag([sr * sr, st * st]) @ rot.T + np.eye(2) * noise.pose_std_m**2
    return WorldObservation(obs.stamp_s, wx, wy, float(cov[0, 0]), float(cov[0, 1]), float(cov[1, 1]), source)


@dataclass(frozen=True, slots=True)
class TargetEstimate:
    """The fused target state at ``stamp_s``: position, velocity and position covariance."""

    stamp_s: float
    x_m: float
    y_m: float
    vx_mps: float
    vy_mps: float
    var_xx_m2: float
    var_xy_m2: float
    var_yy_m2: float
    updates: int
    last_update_s: float

    @property
    def std_m(self) -> float:
        """Scalar position uncertainty √(trace/2), metres."""
        return math.sqrt(max(0.0, 0.5 * (self.var_xx_m2 + self.var_yy_m2)))


@dataclass(frozen=True, slots=True)
class FilterSettings:
    accel_std_mps2: float = 0.35
    """Process noise: white acceleration density of the target, m/s² (a 0.3 m/s circle of 0.5 m
    radius has 0.18 m/s² centripetal acceleration)."""
    initial_speed_std_mps: float = 0.5
    max_lag_s: float = 0.6
    gate_chi2: float = 16.0
    reset_after: int = 8
    stale_after_s: float = 3.0
    """No accepted update for this long: the estimate is withdrawn."""
    forget_after_s: float = 10.0
    """No accepted update for this long: the next observation starts the filter afresh.  Between
    ``stale_after_s`` and this, an observation is an ordinary (gated) update of the coasted
    state, so a gap of a few seconds keeps the learnt velocity and turn rate (re-initialising
    with v = 0 put the ring 0.3–0.7 m off for seconds); a wrong coast is caught by the gate's
    reset after ``reset_after`` rejections."""
    turn_rate_tau_s: float = 1.0
    """Time constant of the turn-rate estimate (0 = pure constant velocity)."""
    turn_min_speed_mps: float = 0.08
    max_turn_rate_radps: float = 1.5


class TargetFilter:
    """Constant-velocity Kalman filter on [x, y, vx, vy] with out-of-sequence updates."""

    def __init__(self, settings: FilterSettings = FilterSettings()) -> None:
        self.settings = settings
        self.x: Matrix = np.zeros(4)
        self.P: Matrix = np.eye(4)
        self.t_s = -math.inf
        self.initialised = False
        self.updates = 0
        self.rejected = 0
        self.ignored_late = 0
        self.last_update_s = -math.inf
        self._consecutive_rejects = 0
        self.turn_rate_radps = 0.0
        """Estimated turn rate of the target's velocity, used for prediction (coordinated turn)."""
        self._heading_s = -math.inf
        self._heading = math.nan

    def reset(self) -> None:
        self.initialised = False
        self.t_s = -math.inf
        self._consecutive_rejects = 0

    def _q(self, dt: float) -> Matrix:
        q = self.settings.accel_std_mps2**2
        dt2, dt3 = dt * dt / 2.0, dt**3 / 3.0
        return q * np.array(
            [[dt3, 0, dt2, 0], [0, dt3, 0, dt2], [dt2, 0, dt, 0], [0, dt2, 0, dt]], dtype=float
        )

    def _f(self, dt: float) -> Matrix:
        """Transition over ``dt``: constant velocity, or a coordinated turn at the estimated ω."""
        f = np.eye(4)
        w = self.turn_rate_radps
        if abs(w * dt) < 1e-6:
            f[0, 2] = f[1, 3] = dt
            return f
        s, c = math.sin(w * dt), math.cos(w * dt)
        f[0, 2], f[0, 3] = s / w, -(1.0 - c) / w
        f[1, 2], f[1, 3] = (1.0 - c) / w, s / w
        f[2, 2], f[2, 3], f[3, 2], f[3, 3] = c, -s, s, c
        return f

    def _learn_turn_rate(self, dt: float, heading_before: float) -> None:
        """Low-pass the turn rate from the heading change of the velocity estimate."""
        st = self.settings
        speed = math.hypot(self.x[2], self.x[3])
        if st.turn_rate_tau_s <= 0.0 or dt <= 0.0 or speed < st.turn_min_speed_mps or not math.isfinite(heading_before):
            return
        rate = math.atan2(math.sin(math.atan2(self.x[3], self.x[2]) - heading_before),
                          math.cos(math.atan2(self.x[3], self.x[2]) - heading_before)) / dt
        alpha = min(1.0, dt / st.turn_rate_tau_s)
        w = self.turn_rate_radps + alpha * (rate - self.turn_rate_radps)
        self.turn_rate_radps = max(-st.max_turn_rate_radps, min(st.max_turn_rate_radps, w))

    def _predict(self, t_s: float) -> None:
        dt = t_s - self.t_s
        if dt > 0.0:
            f = self._f(dt)
            self.x = f @ self.x
            self.P = f @ self.P @ f.T + self._q(dt)
            self.t_s = t_s

    def _initialise(self, obs: WorldObservation) -> None:
        self.turn_rate_radps = 0.0
        self._heading_s = -math.inf
        self._heading = math.nan
        self.x = np.array([obs.x_m, obs.y_m, 0.0, 0.0])
        v = self.settings.initial_speed_std_mps**2
        self.P = np.zeros((4, 4))
        self.P[:2, :2] = obs.covariance()
        self.P[2, 2] = self.P[3, 3] = v
        self.t_s = obs.stamp_s
        self.initialised = True
        self.updates += 1
        self.last_update_s = obs.stamp_s
        self._consecutive_rejects = 0

    def update(self, obs: WorldObservation) -> bool:
        """Fuse one observation; returns whether it was used."""
        if not all(math.isfinite(v) for v in (obs.stamp_s, obs.x_m, obs.y_m, obs.var_xx_m2, obs.var_yy_m2)):
            return False
        if not self.initialised or obs.stamp_s - self.last_update_s > self.settings.forget_after_s:
            self._initialise(obs)
            return True
        lag = self.t_s - obs.stamp_s
        if lag > self.settings.max_lag_s:
            self.ignored_late += 1
            return False
        # H = [I₂  −lag·I₂] (lag = 0 for an in-order measurement); written out, it is cheap.
        r = obs.covariance()
        if lag > 0.0:
            r = r + self._q(lag)[:2, :2]
        else:
            lag = 0.0
            self._predict(obs.stamp_s)
        p = self.P
        pht = p[:, :2] - lag * p[:, 2:]
        s = pht[:2] - lag * pht[2:] + r
        det = s[0, 0] * s[1, 1] - s[0, 1] * s[1, 0]
        if not det > 1e-18:
            return False
        s_inv = np.array([[s[1, 1], -s[0, 1]], [-s[1, 0], s[0, 0]]]) / det
        innovation = np.array([obs.x_m, obs.y_m]) - (self.x[:2] - lag * self.x[2:])
        if float(innovation @ s_inv @ innovation) > self.settings.gate_chi2:
            self.rejected += 1
            self._consecutive_rejects += 1
            if self._consecutive_rejects >= self.settings.reset_after:
                self._initialise(obs)
                return True
            return False
        k = pht @ s_inv
        self.x = self.x + k @ innovation
        p = p - k @ s @ k.T
        self.P = 0.5 * (p + p.T)
        if self.t_s - self._heading_s >= 0.1:
            self._learn_turn_rate(self.t_s - self._heading_s, self._heading)
            self._heading_s = self.t_s
            self._heading = math.atan2(self.x[3], self.x[2])
        self.updates += 1
        self.last_update_s = max(self.last_update_s, obs.stamp_s)
        self._consecutive_rejects = 0
        return True

    def estimate(self, t_s: float) -> TargetEstimate | None:
        """The estimate predicted to ``t_s`` (state unchanged); ``None`` when none or stale."""
        if not self.initialised or t_s - self.last_update_s > self.settings.stale_after_s:
            return None
        dt = max(0.0, t_s - self.t_s)
        f = self._f(dt)
        x = f @ self.x
        p = f @ self.P @ f.T + self._q(dt)
        return TargetEstimate(
            t_s, float(x[0]), float(x[1]), float(x[2]), float(x[3]),
            float(p[0, 0]), float(p[0, 1]), float(p[1, 1]), self.updates, self.last_update_s,
        )
