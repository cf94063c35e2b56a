"""The target and every robot's odometry error, estimated together: one joint Kalman filter.

Why.  Each robot's pose is its own odometry in the shared world frame, and odometry drifts: the
gyro's bias turns a robot's heading by a degree or two a minute, and every metre driven with the
heading off moves its position sideways.  A robot sighting the ball from a pose off by (δp, δθ)
puts it δp + δθ·(range) from where it is.  The classic filter (:mod:`qbotd.estimation.target`)
fuses every robot's sightings as if their frames agreed, so the shared estimate sits wherever the
robot that sees the ball at the moment puts it, and the ring is centred on it, not on the ball:
on the demo's moving ball the spacing error grows past 5° within a minute (docs/fleet.md).

Model.  The state is the target [x, y, vx, vy] in the fleet frame (coordinated turn at the learnt
turn rate, as in the classic filter) and, per robot k, its odometry error e_k = [tx, ty, a, β]:

- the robot's pose in the fleet frame is (x + tx, y + ty, θ + a), its odometry pose (x, y, θ);
- the heading error drifts at β (the gyro bias and scale error on a steady turn): a' = β;
- when the odometry moves by Δp, the position error moves by a·J·Δp, J the 90° rotation — the
  driven step pointed a off (:meth:`CooperativeFilter.move`);
- a sighting q (world frame as the robot computed it) made from odometry position o is the
  target seen from the corrected pose: b = o + t + R(a)(q − o), so q = o + R(−a)(b − o − t).

What fixes the frame.  Nothing absolute: the priors (start poses known to a couple of centimetres
and a degree, ``OdometryErrorModel``) hold the fleet frame's mean where the start poses put it.
The sightings reveal the robots' errors *relative to each other* — which is what the spacing
around the target depends on — through the target's motion model: a ball seen by robot i and,
two seconds later, by robot j, cannot have jumped sideways.  That needs a model that coasts
tightly, hence ``target_accel_std_mps2`` (0.01 m/s², against the classic filter's 0.1, which had
to absorb the robots' disagreement as target acceleration).  A manoeuvre beyond it fails the χ²
gate and restarts the target part, as in the classic filter; the robots' errors are kept.

Cost.  Dense covariance of 4 + 4n states; every update touches all of it (O(n²)).  Robots beyond
``max_robots`` (first heard, first served; this robot always has a slot) are fused with no error
state, as the classic filter would.  Pure: no clocks of its own, no I/O; seconds on the fleet clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qbotd.core.geometry import Pose2D
from qbotd.estimation.target import Cov as _Cov
from qbotd.estimation.target import (
    FilterSettings,
    Matrix,
    TargetEstimate,
    TrackPolicy,
    WorldObservation,
    learned_turn_rate,
    predict_target,
    turn_transition,
)

_BALL = 4
_PER_ROBOT = 4


@dataclass(frozen=True, slots=True)
class OdometryErrorModel:
    """Prior and drift of one robot's odometry error, and the target model that makes it observable."""

    initial_position_std_m: float = 0.02
    """How well a robot is placed on its configured start pose."""
    initial_heading_std_rad: float = math.radians(1.0)
    initial_drift_std_radps: float = math.radians(0.02)
    """The heading drift rate's prior: the gyro bias (Yujin: ~1°/min typical, 2°/min at worst)."""
    position_walk_m: float = 0.003
    """Position error random walk, m/√s: wheel slip and encoder noise."""
    heading_walk_rad: float = 0.002
    """Heading error random walk, rad/√s: gyro noise, scale error on a changing turn rate."""
    drift_walk_radps: float = 1e-5
    """Drift-rate random walk, rad/s/√s: the bias wanders slowly with temperature."""
    target_accel_std_mps2: float = 0.01
    """The target's white acceleration beyond the coordinated turn, m/s² (replaces the classic
    filter's ``accel_std_mps2``): small, so a handover between two robots' sightings measures
    their relative error instead of moving the target.  80 s demo runs within 5° (seeds 0–29) at
    0.005 / 0.01 / 0.02 / 0.03 / 0.05: 24 / 27 / 25 / 21 / 17 of 30 (docs/fleet.md)."""
    turn_rate_tau_max_s: float = 5.0
    """The target's turn rate is the classic filter's low-pass of its velocity's heading change,
    with a growing memory: a running mean while the track is younger than this, then a low-pass
    of this time constant.  The fixed 3 s of the classic filter left the coasts of the longest
    gaps 5–7 cm off (with the true turn rate those seeds pass); a fixed 5 s learns too slowly
    after a start (38/60)."""
    young_accel_std_mps2: float = 0.1
    young_s: float = 10.0
    """For this long after the target part (re)starts, its acceleration noise is the classic
    filter's: until the turn rate is learnt, the model's misfit is no robot's error."""
    max_jump_m: float = 0.5
    """An odometry step longer than this is a restart or a re-placement: that robot's error
    starts again from the prior."""


@dataclass(frozen=True, slots=True)
class OdometryCorrection:
    """A robot's estimated odometry error: add it to an odometry pose to get the fleet-frame pose."""

    dx_m: float = 0.0
    dy_m: float = 0.0
    dtheta_rad: float = 0.0

    def pose(self, odometry: Pose2D) -> Pose2D:
        """The fleet-frame pose of a robot at ``odometry``."""
        return Pose2D(odometry.x_m + self.dx_m, odometry.y_m + self.dy_m, odometry.theta_rad + self.dtheta_rad)

    def to_odometry(self, x_m: float, y_m: float, about: Pose2D) -> tuple[float, float]:
        """A fleet-frame point as the robot at odometry pose ``about`` would place it in its own frame."""
        dx, dy = x_m - about.x_m - self.dx_m, y_m - about.y_m - self.dy_m
        c, s = math.cos(self.dtheta_rad), math.sin(self.dtheta_rad)
        return about.x_m + c * dx + s * dy, about.y_m - s * dx + c * dy


class CooperativeFilter(TrackPolicy):
    """Joint filter of the target and the robots' odometry errors (module docstring).

    Same policy as :class:`~qbotd.estimation.target.TargetFilter`: out-of-sequence updates up to
    ``max_lag_s`` (the target retrodicted, the slowly drifting errors taken as they are now), the
    χ² gate with a restart after ``reset_after`` rejections, ``stale_after_s`` and
    ``forget_after_s``.  A restart re-initialises the target and its correlations only."""

    def __init__(
        self,
        own_id: str,
        settings: FilterSettings = FilterSettings(),
        model: OdometryErrorModel = OdometryErrorModel(),
        max_robots: int = 12,
    ) -> None:
        super().__init__(settings)
        self.model = model
        self.max_robots = max(1, max_robots)
        self._x: Matrix = np.zeros(_BALL)
        self._p: Matrix = np.eye(_BALL)
        self._slots: dict[str, int] = {}
        """Robot → its slot number j; its error block starts at 4 + 4j."""
        self._odometry: list[tuple[float, float]] = []
        self._pending: list[list[float]] = []
        """Odometry displacement per slot not yet applied to the state (applied before any
        update or prediction: the heading error changes too slowly to matter in between)."""
        self._walk: Matrix = np.zeros(0)
        self._identity: Matrix = np.eye(_BALL)
        self._f_drift = self._f_moves = self._q_flat = np.zeros(0, dtype=np.intp)
        self._move_signs: Matrix = np.zeros(0)
        self.turn_rate_radps = 0.0
        self._velocity_s = -math.inf
        self._velocity_heading = math.nan
        self._ball: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self._ball_cov: _Cov = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 1.0)
        self._slot(own_id)

    # -- the robots' error states -----------------------------------------------------------------
    def _slot(self, robot_id: str) -> int | None:
        """The robot's slot (its error block added from the prior on first use); ``None`` when full."""
        j = self._slots.get(robot_id)
        if j is not None or len(self._slots) >= self.max_robots:
            return j
        j = len(self._slots)
        self._slots[robot_id] = j
        self._odometry.append((math.nan, math.nan))
        self._pending.append([0.0, 0.0])
        n = _BALL + _PER_ROBOT * (j + 1)
        self._x = np.concatenate([self._x, np.zeros(_PER_ROBOT)])
        p = np.zeros((n, n))
        p[: n - _PER_ROBOT, : n - _PER_ROBOT] = self._p
        self._p = p
        first = _BALL + _PER_ROBOT * np.arange(j + 1, dtype=np.intp)
        tx, ty, heading, drift = first, first + 1, first + 2, first + 3
        m = self.model
        walk = [m.position_walk_m**2, m.position_walk_m**2, m.heading_walk_rad**2, m.drift_walk_radps**2]
        self._walk = np.tile(walk, j + 1)
        # Flat indices into F and P (n × n) for _advance: F[a, β]; F[ty, a] = dx and F[tx, a] = −dy
        # (in the order of the pending moves: every dx, then every dy); Q's target terms, then
        # every error state's diagonal.
        self._identity = np.eye(n)
        self._f_drift = heading * n + drift
        self._f_moves = np.concatenate((ty * n + heading, tx * n + heading))
        self._move_signs = np.concatenate((np.ones(j + 1), -np.ones(j + 1)))
        target_q = [(0, 0), (1, 1), (2, 2), (3, 3), (0, 2), (2, 0), (1, 3), (3, 1)]
        diagonal = np.arange(_BALL, n)
        self._q_flat = np.concatenate(([r * n + c for r, c in target_q], diagonal * n + diagonal)).astype(np.intp)
        self._reset_robot(j)
        return j

    def _reset_robot(self, j: int) -> None:
        m = self.model
        k = _BALL + _PER_ROBOT * j
        block = slice(k, k + _PER_ROBOT)
        self._x[block] = 0.0
        self._p[block, :] = 0.0
        self._p[:, block] = 0.0
        self._p[block, block] = np.diag(
            [m.initial_position_std_m**2, m.initial_position_std_m**2,
             m.initial_heading_std_rad**2, m.initial_drift_std_radps**2]
        )
        self._pending[j] = [0.0, 0.0]

    def correction(self, robot_id: str) -> OdometryCorrection:
        """The robot's current odometry error (zero for a robot without an error state)."""
        j = self._slots.get(robot_id)
        if j is None:
            return OdometryCorrection()
        k = _BALL + _PER_ROBOT * j
        tx, ty, a = self._x[k : k + 3].tolist()
        dx, dy = self._pending[j]
        return OdometryCorrection(tx - a * dy, ty + a * dx, a)

    def heading_std_rad(self, robot_id: str) -> float:
        """1-σ of the robot's heading error estimate (``inf`` without an error state)."""
        j = self._slots.get(robot_id)
        if j is None:
            return math.inf
        k = _BALL + _PER_ROBOT * j + 2
        return math.sqrt(max(0.0, float(self._p[k, k])))

    def move(self, robot_id: str, x_m: float, y_m: float) -> None:
        """The robot's odometry position is now (x, y): its position error turns with the step
        (t ← t + a·J·Δp; accumulated, applied by :meth:`_advance`)."""
        j = self._slot(robot_id)
        if j is None or not (math.isfinite(x_m) and math.isfinite(y_m)):
            return
        last_x, last_y = self._odometry[j]
        self._odometry[j] = (x_m, y_m)
        if math.isnan(last_x):
            return
        dx, dy = x_m - last_x, y_m - last_y
        if dx * dx + dy * dy > self.model.max_jump_m**2:
            self._reset_robot(j)
            return
        pending = self._pending[j]
        pending[0] += dx
        pending[1] += dy

    # -- time -------------------------------------------------------------------------------------
    def _advance(self, t_s: float) -> None:
        """Apply the accumulated odometry displacements and predict to ``t_s`` (if later): one
        transition F for both, x ← F x, P ← F P Fᵀ + Q.  F is the identity but for the target's
        coordinated turn, t += a·J·Δp per robot (the steps driven since the last call, taken
        with the current a) and a += β·dt.  Written on flat indices: numpy's per-call cost on
        these small arrays is most of the filter's time."""
        dt = max(0.0, t_s - self.t_s)
        f = self._identity.copy()
        flat = f.reshape(-1)
        moves = np.array(self._pending).T.reshape(-1)  # all dx, then all dy
        for pending in self._pending:
            pending[0] = pending[1] = 0.0
        if dt > 0.0:
            b00, b01, b10, b11, c, s = turn_transition(self.turn_rate_radps, dt)
            f[0, 2], f[0, 3], f[1, 2], f[1, 3] = b00, b01, b10, b11
            f[2, 2], f[2, 3], f[3, 2], f[3, 3] = c, -s, s, c
            flat[self._f_drift] = dt
        flat[self._f_moves] = moves * self._move_signs
        self._x = f @ self._x
        p = f @ self._p @ f.T
        if dt > 0.0:
            q = self._accel_var()
            qa, qb, qc = q * dt**3 / 3.0, q * dt * dt / 2.0, q * dt
            p.reshape(-1)[self._q_flat] += np.concatenate(((qa, qa, qc, qc, qb, qb, qb, qb), self._walk * dt))
            self.t_s = t_s
        self._p = p

    def _accel_var(self) -> float:
        m = self.model
        young = self.t_s - self.started_s < m.young_s
        return (m.young_accel_std_mps2 if young else m.target_accel_std_mps2) ** 2

    def _initialise(self, obs: WorldObservation, observer: tuple[float, float]) -> None:
        bx, by = self._corrected(obs, observer)
        self.turn_rate_radps = 0.0
        self._velocity_s = -math.inf
        self._velocity_heading = math.nan
        self._x[:_BALL] = (bx, by, 0.0, 0.0)
        self._p[:_BALL, :] = 0.0
        self._p[:, :_BALL] = 0.0
        v = self.settings.initial_speed_std_mps**2
        self._p[:_BALL, :_BALL] = np.diag([0.0, 0.0, v, v])
        self._p[:2, :2] = obs.covariance()
        self._started(obs.stamp_s)
        self._cache_target()

    def _cache_target(self) -> None:
        """The target part as plain floats, for :meth:`estimate` (called far more than update)."""
        x, p = self._x[:_BALL].tolist(), self._p[:_BALL, :_BALL].tolist()
        self._ball = (x[0], x[1], x[2], x[3])
        self._ball_cov = (p[0][0], p[0][1], p[0][2], p[0][3], p[1][1], p[1][2], p[1][3], p[2][2], p[2][3], p[3][3])

    def _corrected(self, obs: WorldObservation, observer: tuple[float, float]) -> tuple[float, float]:
        """The sighting moved by its robot's current error estimate (b = o + t + R(a)(q − o))."""
        c = self.correction(obs.source)
        ca, sa = math.cos(c.dtheta_rad), math.sin(c.dtheta_rad)
        qx, qy = obs.x_m - observer[0], obs.y_m - observer[1]
        return observer[0] + c.dx_m + ca * qx - sa * qy, observer[1] + c.dy_m + sa * qx + ca * qy

    # -- measurements -----------------------------------------------------------------------------
    def update(self, obs: WorldObservation, observer: tuple[float, float]) -> bool:
        """Fuse one sighting by robot ``obs.source`` made from odometry position ``observer``;
        returns whether it was used."""
        values = (obs.stamp_s, obs.x_m, obs.y_m, obs.var_xx_m2, obs.var_yy_m2, observer[0], observer[1])
        if not all(math.isfinite(v) for v in values):
            return False
        j = self._slot(obs.source)
        if self._starts_afresh(obs.stamp_s):
            self._initialise(obs, observer)
            return True
        if self._too_late(obs.stamp_s):
            return False
        lag, r00, r01, r11 = self._lagged_noise(obs, self._accel_var())
        self._advance(obs.stamp_s)
        x, p = self._x, self._p
        # The predicted sighting h = o + R(−a)(b − lag·v − o − t) and its Jacobian H on the
        # target's [b, v] and, when the robot has an error state, its [t, a].
        bx, by, vx, vy = x[:_BALL].tolist()
        if j is None:
            tx = ty = a = 0.0
            columns: list[int] = [0, 1, 2, 3]
        else:
            k = _BALL + _PER_ROBOT * j
            tx, ty, a = x[k : k + 3].tolist()
            columns = [0, 1, 2, 3, k, k + 1, k + 2]
        dx, dy = bx - lag * vx - observer[0] - tx, by - lag * vy - observer[1] - ty
        ca, sa = math.cos(a), math.sin(a)
        row0 = [ca, sa, -lag * ca, -lag * sa]
        row1 = [-sa, ca, lag * sa, -lag * ca]
        if j is not None:
            row0 += [-ca, -sa, -sa * dx + ca * dy]
            row1 += [sa, -ca, -ca * dx - sa * dy]
        h = np.array([row0, row1])
        ph = p[:, columns] @ h.T
        (s00, s01), (s10, s11) = (h @ ph[columns]).tolist()
        s00, s11, s01 = s00 + r00, s11 + r11, 0.5 * (s01 + s10) + r01
        det = s00 * s11 - s01 * s01
        if not det > 1e-18:
            return False
        e0 = obs.x_m - (observer[0] + ca * dx + sa * dy)
        e1 = obs.y_m - (observer[1] - sa * dx + ca * dy)
        i00, i01, i11 = s11 / det, -s01 / det, s00 / det
        if e0 * (i00 * e0 + i01 * e1) + e1 * (i01 * e0 + i11 * e1) > self.settings.gate_chi2:
            if self._gated():
                self._initialise(obs, observer)
                return True
            return False
        gain = ph @ np.array([[i00, i01], [i01, i11]])
        x += gain @ np.array([e0, e1])
        p -= gain @ ph.T
        if self.updates % 64 == 0:  # P − P Hᵀ S⁻¹ H P is symmetric; keep rounding from making it not
            self._p = 0.5 * (p + p.T)
        if self.t_s - self._velocity_s >= 0.1:
            vx, vy = x[2:4].tolist()
            dt = self.t_s - self._velocity_s
            self.turn_rate_radps = learned_turn_rate(
                self.settings, self.turn_rate_radps, vx, vy, 0.5 * float(self._p[2, 2] + self._p[3, 3]),
                dt, self._velocity_heading, max(dt, min(self.model.turn_rate_tau_max_s, self.t_s - self.started_s)),
            )
            self._velocity_s = self.t_s
            self._velocity_heading = math.atan2(vy, vx)
        self._accepted(obs.stamp_s)
        self._cache_target()
        return True

    def estimate(self, t_s: float) -> TargetEstimate | None:
        """The target predicted to ``t_s`` (state unchanged); ``None`` when none or stale."""
        if self._stale(t_s):
            return None
        return predict_target(
            self._ball, self._ball_cov, self.turn_rate_radps, t_s, max(0.0, t_s - self.t_s), self._accel_var(),
            self.updates, self.last_update_s, self.started_s,
        )
