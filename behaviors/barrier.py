"""Safety layer: decentralised barrier certificates over single-integrator velocities.

Each robot is controlled through a point ``d`` ahead of its axle, p̃ = p + d (cos θ, sin θ), which
is exactly a single integrator: with [v; ω] = diag(1, 1/d) R(θ)ᵀ u, the point moves with ṗ̃ = u.
For every neighbour j within ``sensing_radius_m``:

    h_ij = ‖p̃_i − p̃_j‖² − D²,     −2 (p̃_i − p̃_j)ᵀ u_i ≤ (γ/2) h_ij³

— robot i takes half of the pairwise condition −2Δpᵀ(u_i − u_j) ≤ γ h³ and j the other half, so
the pair's condition holds whenever both robots satisfy their own (Robotarium's decentralised
form).  A moving obstacle (the target, velocity v_t) takes the whole responsibility:
−2 (p̃_i − p_t)ᵀ (u_i − v_t) ≤ γ h³.  Then ḣ ≥ −γ h³ and h never crosses 0 (forward invariance).

Saturation without breaking it: the wheel limits |v ± ω b/2| ≤ v_max and |ω| ≤ ω_max are linear
in u, so they are constraints of the same QP instead of a clip afterwards — the answer already
respects them.  The pairwise constraints' feasible set is convex and contains u = 0 whenever every
h ≥ 0, so it is never empty, and the base's curvature-keeping scaling (u → s u, 0 < s ≤ 1) keeps
any safe u safe.  Distances: if ‖p̃_i − p̃_j‖ ≥ D then ‖p_i − p_j‖ ≥ D − 2d, so D = D_s + 2d + margin.

The QP, min ‖u − u_nom‖² s.t. A u ≤ b in two variables, is solved exactly by enumerating the
candidates (unconstrained optimum, projections on each constraint line, pairwise vertices): the
optimum of a strictly convex 2-D QP has at most two active constraints.  Pure numpy, vectorised.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Matrix = npt.NDArray[np.float64]
Vec2 = tuple[float, float]

_TOL = 1e-9


@dataclass(frozen=True, slots=True)
class SafetyParams:
    """Barrier parameters (SI).  Distances are between robot *centres*."""

    safety_distance_m: float = 0.45
    target_clearance_m: float = 0.45
    gamma: float = 4.0
    """Barrier gain γ (1/(m⁶·s)): how fast h may decay near the boundary."""
    point_ahead_m: float = 0.08
    margin_m: float = 0.05
    """Extra distance for sampling, mesh latency and acceleration limits."""
    sensing_radius_m: float = 2.5
    wheel_base_m: float = 0.235
    max_wheel_speed_mps: float = 0.5
    max_angular_speed_radps: float = 3.0

    @property
    def pair_distance_m(self) -> float:
        """D for the points ahead."""
        return self.safety_distance_m + 2.0 * abs(self.point_ahead_m) + self.margin_m

    @property
    def obstacle_distance_m(self) -> float:
        return self.target_clearance_m + abs(self.point_ahead_m) + self.margin_m


@dataclass(frozen=True, slots=True)
class Obstacle:
    """A moving disc to keep ``clearance_m`` (centre to robot centre) away from."""

    x_m: float
    y_m: float
    vx_mps: float = 0.0
    vy_mps: float = 0.0
    clearance_m: float | None = None


def point_ahead(x_m: float, y_m: float, theta_rad: float, d_m: float) -> Vec2:
    """p̃ = p + d (cos θ, sin θ)."""
    return x_m + d_m * math.cos(theta_rad), y_m + d_m * math.sin(theta_rad)


def to_unicycle(theta_rad: float, u: Vec2, d_m: float) -> tuple[float, float]:
    """[v; ω] = diag(1, 1/d) R(θ)ᵀ u  (the point ahead then moves with velocity u)."""
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    return c * u[0] + s * u[1], (-s * u[0] + c * u[1]) / d_m


def actuator_constraints(theta_rad: float, p: SafetyParams) -> tuple[Matrix, Matrix]:
    """Wheel-speed and yaw-rate limits as A u ≤ b (u = world-frame velocity of the point ahead)."""
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    along = np.array([c, s])
    across = np.array([-s, c]) / p.point_ahead_m  # ω as a function of u
    half_b = 0.5 * p.wheel_base_m
    rows = [along + half_b * across, along - half_b * across, across]
    limits = [p.max_wheel_speed_mps, p.max_wheel_speed_mps, p.max_angular_speed_radps]
    a = np.array([r for row in rows for r in (row, -row)])
    b = np.array([lim for lim in limits for _ in (0, 1)])
    return a, b


def barrier_constraints(
    own: Vec2, neighbours: Sequence[Vec2], obstacles: Sequence[Obstacle], p: SafetyParams
) -> tuple[Matrix, Matrix]:
    """Rows of A u ≤ b for the neighbours (half responsibility) and obstacles (full)."""
    pi = np.asarray(own, dtype=float)
    blocks_a: list[Matrix] = []
    blocks_b: list[Matrix] = []
    if len(neighbours):
        diff = pi - np.asarray(neighbours, dtype=float).reshape(-1, 2)
        dist2 = np.einsum("ij,ij->i", diff, diff)
        near = dist2 <= p.sensing_radius_m**2
        h = dist2[near] - p.pair_distance_m**2
        blocks_a.append(-2.0 * diff[near])
        blocks_b.append(0.5 * p.gamma * h**3)
    for ob in obstacles:
        clearance = ob.clearance_m if ob.clearance_m is not None else p.target_clearance_m
        dist_req = clearance + abs(p.point_ahead_m) + p.margin_m
        diff1 = pi - np.array([ob.x_m, ob.y_m])
        h1 = float(diff1 @ diff1) - dist_req**2
        row = -2.0 * diff1
        blocks_a.append(row[None, :])
        blocks_b.append(np.array([p.gamma * h1**3 + float(row @ np.array([ob.vx_mps, ob.vy_mps]))]))
    if not blocks_a:
        return np.zeros((0, 2)), np.zeros(0)
    return np.vstack(blocks_a), np.concatenate(blocks_b)


@functools.lru_cache(maxsize=256)
def _pairs(m: int) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    i, j = np.triu_indices(m, 1)
    return i, j


def solve_qp_2d(u_nom: Vec2, a: Matrix, b: Matrix) -> tuple[Vec2, bool]:
    """argmin ‖u − u_nom‖² s.t. a u ≤ b; returns (u, feasible).  Infeasible → (0, 0), False."""
    u0 = np.asarray(u_nom, dtype=float)
    if a.shape[0] == 0 or bool(np.all(a @ u0 <= b + _TOL)):
        return (float(u0[0]), float(u0[1])), True
    norms2 = np.einsum("ij,ij->i", a, a)
    ok = norms2 > 1e-18
    a, b, norms2 = a[ok], b[ok], norms2[ok]
    excess = a @ u0 - b
    projections = u0 - (excess / norms2)[:, None] * a
    # A violated constraint whose projection is feasible gives the optimum at once: the
    # projection minimises over that half-plane, which contains the feasible set.
    violated = excess > _TOL
    proj_ok = np.all(projections @ a.T <= b[None, :] + 1e-7 * (1.0 + np.abs(b[None, :])), axis=1)
    direct = np.flatnonzero(violated & proj_ok)
    if direct.size:
        best1 = projections[direct[0]]
        return (float(best1[0]), float(best1[1])), True
    cands = [projections]
    m = a.shape[0]
    if m >= 2:
        i, j = _pairs(m)
        det = a[i, 0] * a[j, 1] - a[i, 1] * a[j, 0]
        good = np.abs(det) > 1e-12
        i, j, det = i[good], j[good], det[good]
        x = (b[i] * a[j, 1] - a[i, 1] * b[j]) / det
        y = (a[i, 0] * b[j] - b[i] * a[j, 0]) / det
        cands.append(np.stack([x, y], axis=1))
    pts = np.concatenate(cands, axis=0)
    feasible = np.all(pts @ a.T <= b[None, :] + 1e-7 * (1.0 + np.abs(b[None, :])), axis=1)
    if not bool(np.any(feasible)):
        return (0.0, 0.0), False
    pts = pts[feasible]
    best = pts[int(np.argmin(np.sum((pts - u0) ** 2, axis=1)))]
    return (float(best[0]), float(best[1])), True


@dataclass(frozen=True, slots=True)
class SafeCommand:
    """The safety layer's answer: the safe point-ahead velocity and the unicycle command."""

    u: Vec2
    linear_mps: float
    angular_radps: float
    modified: bool
    feasible: bool


def safe_unicycle_command(
    pose: tuple[float, float, float],
    u_nom: Vec2,
    neighbours: Sequence[Vec2],
    obstacles: Sequence[Obstacle],
    p: SafetyParams,
) -> SafeCommand:
    """Filter ``u_nom`` (desired velocity of the point ahead, world frame) for robot ``pose``.

    ``neighbours`` are the peers' controlled points (each peer publishes its own signed d);
    ``p.point_ahead_m`` is this robot's (negative when it drives in reverse).
    If the obstacle constraints cannot be met together with the limits, the robot keeps the
    inter-robot constraints and the limits and drops the obstacle rows (it is then pushed away
    as hard as the wheels allow by the next steps); with none met, it stops.
    """
    x, y, th = pose
    own = point_ahead(x, y, th, p.point_ahead_m)
    others = list(neighbours)
    a_act, b_act = actuator_constraints(th, p)
    a_bar, b_bar = barrier_constraints(own, others, obstacles, p)
    u, feasible = solve_qp_2d(u_nom, np.vstack([a_bar, a_act]), np.concatenate([b_bar, b_act]))
    if not feasible and obstacles:
        a_bar, b_bar = barrier_constraints(own, others, (), p)
        u, feasible = solve_qp_2d(u_nom, np.vstack([a_bar, a_act]), np.concatenate([b_bar, b_act]))
        feasible = False
    v, w = to_unicycle(th, u, p.point_ahead_m)
    modified = math.hypot(u[0] - u_nom[0], u[1] - u_nom[1]) > 1e-6
    return SafeCommand(u, v, w, modified, feasible)
