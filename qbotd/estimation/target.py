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

from qbotd.core.geometry import Pose2D
from qbotd.core.observation import TargetObservation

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
    # R diag(σr², σt²) Rᵀ + σp² I with R the rotation by φ, written out
    m00, m01 = c * (sr * sr), -s * (st * st)
    m10, m11 = s * (sr * sr), c * (st * st)
    pose_var = noise.pose_std_m**2
    return WorldObservation(
        obs.stamp_s, wx, wy, m00 * c + m01 * -s + pose_var, m00 * s + m01 * c, m10 * s + m11 * c + pose_var, source
    )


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
    started_s: float = -math.inf
    """When the filter (re)started on this target: how long its velocity and turn rate have
    been learnt from data."""

    @property
    def std_m(self) -> float:
        """Scalar position uncertainty √(trace/2), metres."""
        return math.sqrt(max(0.0, 0.5 * (self.var_xx_m2 + self.var_yy_m2)))


@dataclass(frozen=True, slots=True)
class FilterSettings:
    accel_std_mps2: float = 0.1
    """Process noise: white acceleration density of the target beyond the coordinated turn, m/s².
    The turn itself is modelled, so this is only what the model does not explain; small, so the
    estimate coasts through the seconds in which no forward-looking camera has the target in
    view (0.35 let a 2.5 s gap drift 6–8 cm; 0.1 keeps it at 2–3 cm on the demo's circle)."""
    initial_speed_std_mps: float = 0.5
    max_lag_s: float = 0.6
    gate_chi2: float = 16.0
    reset_after: int = 8
    stale_after_s: float = 5.0
    """No accepted update for this long: the estimate is withdrawn.  Forward-looking cameras on a
    ring leave gaps of 2.5–3.5 s in which nobody sees the target; the coordinated-turn coast is
    still within a few centimetres then, and withdrawing it stops the ring in the ball's path."""
    forget_after_s: float = 10.0
    """No accepted update for this long: the next observation starts the filter afresh.  Between
    ``stale_after_s`` and this, an observation is an ordinary (gated) update of the coasted
    state, so a gap of a few seconds keeps the learnt velocity and turn rate (re-initialising
    with v = 0 put the ring 0.3–0.7 m off for seconds); a wrong coast is caught by the gate's
    reset after ``reset_after`` rejections."""
    turn_rate_tau_s: float = 3.0
    """Time constant of the turn-rate estimate (0 = pure constant velocity); a few seconds, so
    the noise of single velocity steps averages out of the turn rate used for coasting."""
    turn_min_speed_mps: float = 0.08
    turn_min_speed_snr: float = 3.0
    """Learn the turn rate only while the speed estimate exceeds this many of its own σ."""
    max_turn_rate_radps: float = 1.5


def learned_turn_rate(
    st: FilterSettings, rate_radps: float, vx: float, vy: float, speed_var: float, dt: float, heading_before: float,
    tau_s: float | None = None,
) -> float:
    """The turn-rate estimate after the velocity estimate (vx, vy) turned from ``heading_before``
    over ``dt``: low-passed with ``tau_s`` (default ``turn_rate_tau_s``), unchanged while the
    speed is too small or mostly noise (``speed_var``: the mean variance of one velocity
    component, m²/s²)."""
    speed = math.hypot(vx, vy)
    if st.turn_rate_tau_s <= 0.0 or dt <= 0.0 or speed < st.turn_min_speed_mps or not math.isfinite(heading_before):
        return rate_radps
    # A heading change of a velocity still mostly noise is no turn rate (early, after a restart).
    if speed * speed < st.turn_min_speed_snr**2 * speed_var:
        return rate_radps
    heading = math.atan2(vy, vx)
    rate = math.atan2(math.sin(heading - heading_before), math.cos(heading - heading_before)) / dt
    alpha = min(1.0, dt / (st.turn_rate_tau_s if tau_s is None else tau_s))
    w = rate_radps + alpha * (rate - rate_radps)
    return max(-st.max_turn_rate_radps, min(st.max_turn_rate_radps, w))


_P_INDEX = ((0, 1, 2, 3), (1, 4, 5, 6), (2, 5, 7, 8), (3, 6, 8, 9))
"""Position of P[i][j] in the 10 stored entries of the symmetric 4×4 covariance."""

Cov = tuple[float, float, float, float, float, float, float, float, float, float]
"""Upper triangle of the 4×4 target covariance row by row: p00 p01 p02 p03 p11 p12 p13 p22 p23 p33."""
_Cov = Cov


def turn_transition(w: float, dt: float) -> tuple[float, float, float, float, float, float]:
    """F = [[I, B], [0, R]] over ``dt`` as (b00, b01, b10, b11, c, s), R = [[c, −s], [s, c]]:
    constant velocity (B = dt·I, R = I) when |ω·dt| < 1e-6, else the coordinated turn at ω."""
    if abs(w * dt) < 1e-6:
        return dt, 0.0, 0.0, dt, 1.0, 0.0
    s, c = math.sin(w * dt), math.cos(w * dt)
    return s / w, -(1.0 - c) / w, (1.0 - c) / w, s / w, c, s


def _propagate(
    x: tuple[float, float, float, float], p: _Cov, w: float, dt: float, q: float
) -> tuple[tuple[float, float, float, float], _Cov]:
    """x ← F x,  P ← F P Fᵀ + Q(dt) with Q = q·[[dt³/3 I, dt²/2 I], [dt²/2 I, dt I]],
    written out on the 2×2 blocks of P (Ppp, Ppv, Pvv): the top-left block is
    Ppp + B Pvp + M Bᵀ with M = Ppv + B Pvv, the top-right M Rᵀ, the bottom-right R Pvv Rᵀ."""
    b00, b01, b10, b11, c, s = turn_transition(w, dt)
    x0, x1, x2, x3 = x
    p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = p
    m00 = p02 + b00 * p22 + b01 * p23
    m01 = p03 + b00 * p23 + b01 * p33
    m10 = p12 + b10 * p22 + b11 * p23
    m11 = p13 + b10 * p23 + b11 * p33
    r00, r01 = c * p22 - s * p23, c * p23 - s * p33  # R Pvv
    r10, r11 = s * p22 + c * p23, s * p23 + c * p33
    qa, qb, qc = q * (dt**3 / 3.0), q * (dt * dt / 2.0), q * dt
    return (
        (x0 + b00 * x2 + b01 * x3, x1 + b10 * x2 + b11 * x3, c * x2 - s * x3, s * x2 + c * x3),
        (
            p00 + (b00 * p02 + b01 * p03) + (m00 * b00 + m01 * b01) + qa,
            p01 + (b00 * p12 + b01 * p13) + (m00 * b10 + m01 * b11),
            m00 * c - m01 * s + qb,
            m00 * s + m01 * c,
            p11 + (b10 * p12 + b11 * p13) + (m10 * b10 + m11 * b11) + qa,
            m10 * c - m11 * s,
            m10 * s + m11 * c + qb,
            r00 * c - r01 * s + qc,
            r00 * s + r01 * c,
            r10 * s + r11 * c + qc,
        ),
    )


class TrackPolicy:
    """What both target filters keep besides their state, and the rules they share: the track's
    time and counters, when an observation (re)starts it, gate rejections and restarts, staleness.

    Subclasses set the state; these methods only keep the books."""

    def __init__(self, settings: FilterSettings) -> None:
        self.settings = settings
        self.t_s = -math.inf
        """The filter's time: the newest observation it predicted to."""
        self.initialised = False
        self.updates = 0
        self.rejected = 0
        self.ignored_late = 0
        self.last_update_s = -math.inf
        self.started_s = -math.inf
        """Stamp of the observation the filter last (re)initialised from."""
        self._consecutive_rejects = 0

    def _starts_afresh(self, stamp_s: float) -> bool:
        """No track yet, or none for ``forget_after_s``: this observation starts one."""
        return not self.initialised or stamp_s - self.last_update_s > self.settings.forget_after_s

    def _too_late(self, stamp_s: float) -> bool:
        """Older than ``max_lag_s`` behind the filter's time: counted and ignored."""
        if self.t_s - stamp_s > self.settings.max_lag_s:
            self.ignored_late += 1
            return True
        return False

    def _lagged_noise(self, obs: WorldObservation, accel_var: float) -> tuple[float, float, float, float]:
        """(lag, R) for an observation ``lag`` s behind the filter's time (0 when in order): R
        grown by the white-acceleration noise ``accel_var`` accumulated over the lag."""
        lag = max(0.0, self.t_s - obs.stamp_s)
        extra = accel_var * (lag**3 / 3.0)
        return lag, obs.var_xx_m2 + extra, obs.var_xy_m2, obs.var_yy_m2 + extra

    def _started(self, stamp_s: float) -> None:
        self.t_s = stamp_s
        self.started_s = stamp_s
        self.initialised = True
        self.updates += 1
        self.last_update_s = stamp_s
        self._consecutive_rejects = 0

    def _gated(self) -> bool:
        """Count a rejected innovation; True when it is the ``reset_after``-th in a row and the
        track should restart on it (a filter locked onto garbage, or a target that jumped)."""
        self.rejected += 1
        self._consecutive_rejects += 1
        return self._consecutive_rejects >= self.settings.reset_after

    def _accepted(self, stamp_s: float) -> None:
        self.updates += 1
        self.last_update_s = max(self.last_update_s, stamp_s)
        self._consecutive_rejects = 0

    def _stale(self, t_s: float) -> bool:
        return not self.initialised or t_s - self.last_update_s > self.settings.stale_after_s


class TargetFilter(TrackPolicy):
    """Constant-velocity Kalman filter on [x, y, vx, vy] with out-of-sequence updates.

    The 4-state maths is written out in plain floats (the covariance as its 10 distinct
    entries): numpy's per-call overhead on 2×2/4×4 arrays cost ~10× the arithmetic, and every
    robot runs this filter on every observation of every peer.  ``x`` and ``P`` give the state
    as arrays for inspection."""

    def __init__(self, settings: FilterSettings = FilterSettings()) -> None:
        super().__init__(settings)
        self._x: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self._p: _Cov = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 1.0)
        self.turn_rate_radps = 0.0
        """Estimated turn rate of the target's velocity, used for prediction (coordinated turn)."""
        self._heading_s = -math.inf
        self._heading = math.nan

    @property
    def x(self) -> Matrix:
        """The state [x, y, vx, vy] (m, m/s) at ``t_s``."""
        return np.array(self._x)

    @property
    def P(self) -> Matrix:
        """The state covariance (4×4) at ``t_s``."""
        return np.array([[self._p[k] for k in row] for row in _P_INDEX])

    def reset(self) -> None:
        self.initialised = False
        self.t_s = -math.inf
        self._consecutive_rejects = 0

    def _learn_turn_rate(self, dt: float, heading_before: float) -> None:
        """Low-pass the turn rate from the heading change of the velocity estimate."""
        self.turn_rate_radps = learned_turn_rate(
            self.settings, self.turn_rate_radps, self._x[2], self._x[3], 0.5 * (self._p[7] + self._p[9]), dt, heading_before
        )

    def _predict(self, t_s: float) -> None:
        dt = t_s - self.t_s
        if dt > 0.0:
            self._x, self._p = _propagate(self._x, self._p, self.turn_rate_radps, dt, self.settings.accel_std_mps2**2)
            self.t_s = t_s

    def _initialise(self, obs: WorldObservation) -> None:
        self.turn_rate_radps = 0.0
        self._heading_s = -math.inf
        self._heading = math.nan
        self._x = (obs.x_m, obs.y_m, 0.0, 0.0)
        v = self.settings.initial_speed_std_mps**2
        self._p = (obs.var_xx_m2, obs.var_xy_m2, 0.0, 0.0, obs.var_yy_m2, 0.0, 0.0, v, 0.0, v)
        self._started(obs.stamp_s)

    def update(self, obs: WorldObservation) -> bool:
        """Fuse one observation; returns whether it was used."""
        if not all(math.isfinite(v) for v in (obs.stamp_s, obs.x_m, obs.y_m, obs.var_xx_m2, obs.var_yy_m2)):
            return False
        if self._starts_afresh(obs.stamp_s):
            self._initialise(obs)
            return True
        if self._too_late(obs.stamp_s):
            return False
        # H = [I₂  −lag·I₂] (lag = 0 for an in-order measurement, predicted to first).
        lag, r00, r01, r11 = self._lagged_noise(obs, self.settings.accel_std_mps2**2)
        if lag == 0.0:
            self._predict(obs.stamp_s)
        p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = self._p
        # P Hᵀ (4×2), row by row
        h00, h01 = p00 - lag * p02, p01 - lag * p03
        h10, h11 = p01 - lag * p12, p11 - lag * p13
        h20, h21 = p02 - lag * p22, p12 - lag * p23
        h30, h31 = p03 - lag * p23, p13 - lag * p33
        # S = H P Hᵀ + R
        s00 = h00 - lag * h20 + r00
        s01 = h01 - lag * h21 + r01
        s11 = h11 - lag * h31 + r11
        det = s00 * s11 - s01 * s01
        if not det > 1e-18:
            return False
        i00, i01, i11 = s11 / det, -s01 / det, s00 / det  # S⁻¹
        x0, x1, x2, x3 = self._x
        e0 = obs.x_m - (x0 - lag * x2)
        e1 = obs.y_m - (x1 - lag * x3)
        if e0 * (i00 * e0 + i01 * e1) + e1 * (i01 * e0 + i11 * e1) > self.settings.gate_chi2:
            if self._gated():
                self._initialise(obs)
                return True
            return False
        # K = P Hᵀ S⁻¹;  x += K e;  P −= K S Kᵀ = (P Hᵀ) Kᵀ (symmetric)
        k00, k01 = h00 * i00 + h01 * i01, h00 * i01 + h01 * i11
        k10, k11 = h10 * i00 + h11 * i01, h10 * i01 + h11 * i11
        k20, k21 = h20 * i00 + h21 * i01, h20 * i01 + h21 * i11
        k30, k31 = h30 * i00 + h31 * i01, h30 * i01 + h31 * i11
        self._x = (x0 + (k00 * e0 + k01 * e1), x1 + (k10 * e0 + k11 * e1),
                   x2 + (k20 * e0 + k21 * e1), x3 + (k30 * e0 + k31 * e1))
        self._p = (
            p00 - (h00 * k00 + h01 * k01), p01 - (h00 * k10 + h01 * k11),
            p02 - (h00 * k20 + h01 * k21), p03 - (h00 * k30 + h01 * k31),
            p11 - (h10 * k10 + h11 * k11), p12 - (h10 * k20 + h11 * k21), p13 - (h10 * k30 + h11 * k31),
            p22 - (h20 * k20 + h21 * k21), p23 - (h20 * k30 + h21 * k31),
            p33 - (h30 * k30 + h31 * k31),
        )
        if self.t_s - self._heading_s >= 0.1:
            self._learn_turn_rate(self.t_s - self._heading_s, self._heading)
            self._heading_s = self.t_s
            self._heading = math.atan2(self._x[3], self._x[2])
        self._accepted(obs.stamp_s)
        return True

    def estimate(self, t_s: float) -> TargetEstimate | None:
        """The estimate predicted to ``t_s`` (state unchanged); ``None`` when none or stale."""
        if self._stale(t_s):
            return None
        return predict_target(
            self._x, self._p, self.turn_rate_radps, t_s, max(0.0, t_s - self.t_s), self.settings.accel_std_mps2**2,
            self.updates, self.last_update_s, self.started_s,
        )


def predict_target(
    x: tuple[float, float, float, float], p: _Cov, turn_rate_radps: float, t_s: float, dt: float, q: float,
    updates: int, last_update_s: float, started_s: float,
) -> TargetEstimate:
    """The target state ``x`` with covariance ``p`` predicted ``dt`` ahead to ``t_s`` as an estimate."""
    x, p = _propagate(x, p, turn_rate_radps, dt, q)
    return TargetEstimate(t_s, x[0], x[1], x[2], x[3], p[0], p[1], p[4], updates, last_update_s, started_s)
