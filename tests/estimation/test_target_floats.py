"""The target filter's plain-float maths against the numpy matrix form it replaced.

``TargetFilter`` writes the 4-state predict/update out in floats (speed: every robot runs it on
every peer observation).  Here the matrix form (F P Fᵀ + Q, K = P Hᵀ S⁻¹, …) is kept as the
reference and both are fed the same seeded random sequences — in order, late, outliers,
gaps, turning targets — step by step: same accept/reject decisions, same state to rounding.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest

from qbotd.core.geometry import Pose2D
from qbotd.core.observation import TargetObservation
from qbotd.estimation.target import (
    FilterSettings,
    ObservationNoise,
    TargetFilter,
    WorldObservation,
    observation_in_world,
)

Matrix = npt.NDArray[np.float64]


class MatrixFilter:
    """The numpy matrix form of the predict/update (same settings, same decisions), for
    comparison; the turn rate is the tested filter's (how it is learnt is a rule, not maths)."""

    def __init__(self, settings: FilterSettings) -> None:
        self.settings = settings
        self.x: Matrix = np.zeros(4)
        self.P: Matrix = np.eye(4)
        self.t_s = -math.inf
        self.initialised = False
        self.last_update_s = -math.inf
        self.rejects = 0
        self.w = 0.0
        """Turn rate: copied from the filter under test (its learning rule is not the maths)."""

    def q(self, dt: float) -> Matrix:
        d2, d3 = dt * dt / 2.0, dt**3 / 3.0
        return self.settings.accel_std_mps2**2 * np.array(
            [[d3, 0, d2, 0], [0, d3, 0, d2], [d2, 0, dt, 0], [0, d2, 0, dt]], dtype=float)

    def f(self, dt: float) -> Matrix:
        f = np.eye(4)
        w = self.w
        if abs(w * dt) < 1e-6:
            f[0, 2] = f[1, 3] = dt
            return f
        s, c = math.sin(w * dt), math.cos(w * dt)
        f[0, 2], f[0, 3], f[1, 2], f[1, 3] = s / w, -(1.0 - c) / w, (1.0 - c) / w, s / w
        f[2, 2], f[2, 3], f[3, 2], f[3, 3] = c, -s, s, c
        return f

    def init(self, o: WorldObservation) -> None:
        self.x = np.array([o.x_m, o.y_m, 0.0, 0.0])
        self.P = np.zeros((4, 4))
        self.P[:2, :2] = [[o.var_xx_m2, o.var_xy_m2], [o.var_xy_m2, o.var_yy_m2]]
        self.P[2, 2] = self.P[3, 3] = self.settings.initial_speed_std_mps**2
        self.t_s = self.last_update_s = o.stamp_s
        self.initialised, self.rejects = True, 0

    def update(self, o: WorldObservation) -> bool:
        st = self.settings
        if not self.initialised or o.stamp_s - self.last_update_s > st.forget_after_s:
            self.init(o)
            return True
        lag = self.t_s - o.stamp_s
        if lag > st.max_lag_s:
            return False
        r = np.array([[o.var_xx_m2, o.var_xy_m2], [o.var_xy_m2, o.var_yy_m2]])
        if lag > 0.0:
            r = r + self.q(lag)[:2, :2]
        else:
            lag = 0.0
            dt = o.stamp_s - self.t_s
            if dt > 0.0:
                f = self.f(dt)
                self.x, self.P, self.t_s = f @ self.x, f @ self.P @ f.T + self.q(dt), o.stamp_s
        h = np.hstack([np.eye(2), -lag * np.eye(2)])
        s = h @ self.P @ h.T + r
        if not np.linalg.det(s) > 1e-18:
            return False
        innovation = np.array([o.x_m, o.y_m]) - h @ self.x
        if float(innovation @ np.linalg.solve(s, innovation)) > st.gate_chi2:
            self.rejects += 1
            if self.rejects >= st.reset_after:
                self.init(o)
                return True
            return False
        k = self.P @ h.T @ np.linalg.inv(s)
        self.x = self.x + k @ innovation
        p = self.P - k @ s @ k.T
        self.P = 0.5 * (p + p.T)
        self.last_update_s = max(self.last_update_s, o.stamp_s)
        self.rejects = 0
        return True

    def estimate(self, t_s: float) -> tuple[Matrix, Matrix]:
        dt = max(0.0, t_s - self.t_s)
        f = self.f(dt)
        return f @ self.x, f @ self.P @ f.T + self.q(dt)


def _sequence(seed: int, n: int = 600) -> list[WorldObservation]:
    """Observations of a target on a circle from three robots: jittered stamps, some late
    (out of order), some outliers, and a gap longer than ``stale_after_s``."""
    rng = np.random.default_rng(seed)
    radius, speed = rng.uniform(0.3, 1.5), rng.uniform(0.0, 0.5)
    out: list[WorldObservation] = []
    t = 0.0
    for k in range(n):
        t += rng.uniform(0.005, 0.05) + (4.0 if k == n // 2 else 0.0)
        stamp = t - (rng.uniform(0.0, 0.4) if rng.random() < 0.3 else 0.0)
        a = speed * stamp / radius
        sx, sy, c = rng.uniform(0.005, 0.05), rng.uniform(0.005, 0.05), rng.uniform(-0.5, 0.5)
        x, y = radius * math.cos(a) + rng.normal(0, sx), radius * math.sin(a) + rng.normal(0, sy)
        if rng.random() < 0.05:
            x += rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 2.0)
        out.append(WorldObservation(stamp, x, y, sx * sx, c * sx * sy, sy * sy, f"r{k % 3}"))
    return out


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("settings", [FilterSettings(), FilterSettings(turn_rate_tau_s=0.0, reset_after=3)])
def test_float_filter_follows_the_matrix_maths(seed: int, settings: FilterSettings) -> None:
    fast, ref = TargetFilter(settings), MatrixFilter(settings)
    decisions = 0
    turning = 0
    for obs in _sequence(seed):
        ref.w = fast.turn_rate_radps  # the coordinated-turn rate this update predicts with
        turning += abs(ref.w) > 0.05
        assert fast.update(obs) == ref.update(obs)
        decisions += 1
        assert fast.t_s == ref.t_s
        np.testing.assert_allclose(fast.x, ref.x, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(fast.P, ref.P, rtol=1e-9, atol=1e-15)
        est = fast.estimate(obs.stamp_s + 0.1)
        ref.w = fast.turn_rate_radps
        if est is not None:
            x, p = ref.estimate(obs.stamp_s + 0.1)
            assert (est.x_m, est.y_m, est.vx_mps, est.vy_mps) == pytest.approx(tuple(x), rel=1e-9, abs=1e-12)
            assert (est.var_xx_m2, est.var_xy_m2, est.var_yy_m2) == pytest.approx((p[0, 0], p[0, 1], p[1, 1]), rel=1e-9, abs=1e-15)
    assert fast.rejected > 0 and fast.updates > 100 and decisions == 600  # the sequence exercised the gate
    if settings.turn_rate_tau_s > 0:
        assert turning > 100  # … and the coordinated-turn transition


def test_observation_covariance_is_the_rotated_polar_noise() -> None:
    """``observation_in_world`` writes R diag(σr², σt²) Rᵀ + σp² I out in floats."""
    rng = np.random.default_rng(11)
    noise = ObservationNoise()
    used = 0
    for _ in range(2000):
        px, py = (float(v) for v in rng.uniform(-3, 3, 2))
        pose = Pose2D(px, py, float(rng.uniform(-math.pi, math.pi)))
        x, y, w = float(rng.uniform(0.3, 4.0)), float(rng.uniform(-1.0, 1.0)), float(rng.uniform(-2, 2))
        got = observation_in_world(pose, TargetObservation(True, 1.0, x_m=x, y_m=y, range_m=math.hypot(x, y)), noise, angular_radps=w)
        if got is None:
            continue  # cut by the image border
        used += 1
        rng_m = math.hypot(x, y)
        sr = noise.range_std_m + noise.range_std_per_m2 * rng_m * rng_m
        st = noise.bearing_std_rad * max(rng_m, 0.1) + abs(w) * noise.timing_s * rng_m
        phi = pose.theta_rad + math.atan2(y, x)
        rot = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
        cov = rot @ np.diag([sr * sr, st * st]) @ rot.T + np.eye(2) * noise.pose_std_m**2
        assert (got.var_xx_m2, got.var_xy_m2, got.var_yy_m2) == pytest.approx((cov[0, 0], cov[0, 1], cov[1, 1]), rel=1e-12, abs=1e-18)
        assert (got.x_m, got.y_m) == pose.to_world(x, y)
    assert used > 500
