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

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Matrix = npt.NDArray[np.float64]
Vec2 = tuple[float, float]

_TOL = 1e-9
_PRUNE_SLACK_MPS = 1e-3
"""Pruning keeps rows that bind within this much beyond the actuator polygon's reach: far
above the candidates' feasibility tolerance (~1e-7), so no tolerance-feasible point is lost."""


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
    growth_mps: float = 0.0
    """How fast the disc's radius grows (an uncertain obstacle: a silent robot that may be
    anywhere within top speed × time since it was heard).  With h = ‖p̃ − c‖² − r(t)², ḣ gains
    −2 r ṙ, so the row's bound loses 2·r·ṙ: the robot must move away at least as fast as the
    disc grows once it is near."""


def point_ahead(x_m: float, y_m: float, theta_rad: float, d_m: float) -> Vec2:
    """p̃ = p + d (cos θ, sin θ)."""
    return x_m + d_m * math.cos(theta_rad), y_m + d_m * math.sin(theta_rad)


def to_unicycle(theta_rad: float, u: Vec2, d_m: float) -> tuple[float, float]:
    """[v; ω] = diag(1, 1/d) R(θ)ᵀ u  (the point ahead then moves with velocity u)."""
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    return c * u[0] + s * u[1], (-s * u[0] + c * u[1]) / d_m


Row = tuple[float, float, float]
"""One constraint a·u ≤ b as (a_x, a_y, b)."""


def actuator_rows(theta_rad: float, p: SafetyParams) -> list[Row]:
    """Wheel-speed and yaw-rate limits as rows a·u ≤ b (u = world-frame velocity of the point
    ahead): ±(v + ω b/2) ≤ v_max, ±(v − ω b/2) ≤ v_max, ±ω ≤ ω_max."""
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    ax, ay = -s / p.point_ahead_m, c / p.point_ahead_m  # ω as a function of u
    half_b = 0.5 * p.wheel_base_m
    rows: list[Row] = []
    for (rx, ry), lim in (
        ((c + half_b * ax, s + half_b * ay), p.max_wheel_speed_mps),
        ((c - half_b * ax, s - half_b * ay), p.max_wheel_speed_mps),
        ((ax, ay), p.max_angular_speed_radps),
    ):
        rows += [(rx, ry, lim), (-rx, -ry, lim)]
    return rows


def actuator_constraints(theta_rad: float, p: SafetyParams) -> tuple[Matrix, Matrix]:
    """:func:`actuator_rows` as arrays (A, b)."""
    return _arrays(actuator_rows(theta_rad, p))


def speed_reach_mps(p: SafetyParams) -> float:
    """The largest ‖u‖ the actuator rows allow: the limits are |v| + (b/2)|ω| ≤ v_max and
    |ω| ≤ ω_max with ‖u‖² = v² + d²ω², whose maximum over that polygon is at a vertex."""
    v_max, w_max, d = p.max_wheel_speed_mps, p.max_angular_speed_radps, p.point_ahead_m
    half_b = 0.5 * p.wheel_base_m
    corner = (max(0.0, v_max - half_b * w_max), w_max) if half_b * w_max < v_max else (0.0, v_max / half_b)
    return math.sqrt(max(v_max * v_max, corner[0] ** 2 + (d * corner[1]) ** 2))


def barrier_rows(own: Vec2, neighbours: Sequence[Vec2], obstacles: Sequence[Obstacle], p: SafetyParams) -> list[Row]:
    """Rows a·u ≤ b for the neighbours within ``sensing_radius_m`` (half responsibility) and
    the obstacles (full), in that order."""
    ox, oy = own
    d2 = p.pair_distance_m**2
    r2 = p.sensing_radius_m**2
    half_gamma = 0.5 * p.gamma
    rows: list[Row] = []
    for nx, ny in neighbours:
        dx, dy = ox - nx, oy - ny
        dist2 = dx * dx + dy * dy
        if dist2 <= r2:
            rows.append((-2.0 * dx, -2.0 * dy, half_gamma * (dist2 - d2) ** 3))
    for ob in obstacles:
        clearance = ob.clearance_m if ob.clearance_m is not None else p.target_clearance_m
        dist_req = clearance + abs(p.point_ahead_m) + p.margin_m
        dx, dy = ox - ob.x_m, oy - ob.y_m
        h = dx * dx + dy * dy - dist_req**2
        rx, ry = -2.0 * dx, -2.0 * dy
        b = p.gamma * h**3 + (rx * ob.vx_mps + ry * ob.vy_mps)
        if ob.growth_mps:
            b -= 2.0 * dist_req * ob.growth_mps
        rows.append((rx, ry, b))
    return rows


def barrier_constraints(
    own: Vec2, neighbours: Sequence[Vec2], obstacles: Sequence[Obstacle], p: SafetyParams
) -> tuple[Matrix, Matrix]:
    """:func:`barrier_rows` as arrays (A, b)."""
    return _arrays(barrier_rows(own, neighbours, obstacles, p))


def prune_rows(rows: Sequence[Row], reach_mps: float) -> list[Row]:
    """Drop rows that hold with margin everywhere within ‖u‖ ≤ ``reach_mps``: b > ‖a‖·reach.

    When every u the other rows allow has ‖u‖ < reach (the actuator rows bound it by
    :func:`speed_reach_mps`), such a row is slack on the whole feasible set, so it changes
    neither the set nor the optimum; and no candidate of :func:`solve_qp_rows` on its line
    (projection or vertex) is feasible, so the solver returns the same point without it."""
    return [r for r in rows if not (r[2] > 0.0 and r[2] * r[2] > (r[0] * r[0] + r[1] * r[1]) * reach_mps * reach_mps)]


def _arrays(rows: Sequence[Row]) -> tuple[Matrix, Matrix]:
    if not rows:
        return np.zeros((0, 2)), np.zeros(0)
    arr = np.array(rows, dtype=float)
    return arr[:, :2].copy(), arr[:, 2].copy()


def solve_qp_2d(u_nom: Vec2, a: Matrix, b: Matrix) -> tuple[Vec2, bool]:
    """argmin ‖u − u_nom‖² s.t. a u ≤ b; returns (u, feasible).  Infeasible → (0, 0), False."""
    a_rows = np.asarray(a, dtype=float).reshape(-1, 2).tolist()
    b_vals = np.asarray(b, dtype=float).reshape(-1).tolist()
    return solve_qp_rows((float(u_nom[0]), float(u_nom[1])), [(r[0], r[1], bv) for r, bv in zip(a_rows, b_vals)])


def _satisfies(x: float, y: float, rows: Sequence[Row]) -> bool:
    """x, y within the candidates' tolerance of every row."""
    for ax, ay, b in rows:
        if ax * x + ay * y > b + 1e-7 * (1.0 + abs(b)):
            return False
    return True


def solve_qp_rows(u_nom: Vec2, rows: Sequence[Row]) -> tuple[Vec2, bool]:
    """:func:`solve_qp_2d` on rows (a_x, a_y, b): the same candidates, order and tolerances,
    in plain floats (numpy's per-call overhead dominates on a handful of rows)."""
    ux, uy = u_nom
    for ax, ay, b in rows:
        if not ax * ux + ay * uy <= b + _TOL:  # (NaN: not feasible)
            break
    else:
        return (ux, uy), True
    rows = [r for r in rows if r[0] * r[0] + r[1] * r[1] > 1e-18]
    cands: list[tuple[float, int, float, float]] = []
    for ax, ay, b in rows:
        excess = (ax * ux + ay * uy) - b
        k = excess / (ax * ax + ay * ay)
        px, py = ux - k * ax, uy - k * ay
        # A violated constraint whose projection is feasible gives the optimum at once: the
        # projection minimises over that half-plane, which contains the feasible set.
        if excess > _TOL and _satisfies(px, py, rows):
            return (px, py), True
        cands.append(((px - ux) ** 2 + (py - uy) ** 2, len(cands), px, py))
    for i, (aix, aiy, bi) in enumerate(rows):
        for ajx, ajy, bj in rows[i + 1 :]:
            det = aix * ajy - aiy * ajx
            if abs(det) > 1e-12:
                x = (bi * ajy - aiy * bj) / det
                y = (aix * bj - bi * ajx) / det
                cands.append(((x - ux) ** 2 + (y - uy) ** 2, len(cands), x, y))
    # The nearest feasible candidate (the first in candidate order among equals).
    cands.sort()
    for _, _, x, y in cands:
        if _satisfies(x, y, rows):
            return (x, y), True
    return (0.0, 0.0), False


@dataclass(frozen=True, slots=True)
class SafeCommand:
    """The safety layer's answer: the safe point-ahead velocity and the unicycle command."""

    u: Vec2
    linear_mps: float
    angular_radps: float
    modified: bool
    feasible: bool
    hard_feasible: bool = True
    """The neighbours', the hard obstacles' and the wheels' rows could be met together (when
    not, ``u`` is zero: the caller stops and holds)."""


def safe_unicycle_command(
    pose: tuple[float, float, float],
    u_nom: Vec2,
    neighbours: Sequence[Vec2],
    obstacles: Sequence[Obstacle],
    p: SafetyParams,
    hard: Sequence[Obstacle] = (),
) -> SafeCommand:
    """Filter ``u_nom`` (desired velocity of the point ahead, world frame) for robot ``pose``.

    ``neighbours`` are the peers' controlled points (each peer publishes its own signed d);
    ``p.point_ahead_m`` is this robot's (negative when it drives in reverse).
    If the obstacle constraints cannot be met together with the limits, the robot keeps the
    inter-robot constraints, the ``hard`` obstacles (what its own depth sees, silent robots'
    uncertainty discs) and the limits and drops the soft obstacle rows (the target: it is then
    pushed away as hard as the wheels allow by the next steps); with none met, it stops.
    """
    x, y, th = pose
    own = point_ahead(x, y, th, p.point_ahead_m)
    act = actuator_rows(th, p)
    reach = speed_reach_mps(p) + _PRUNE_SLACK_MPS
    bar = prune_rows(barrier_rows(own, neighbours, [*obstacles, *hard] if hard else obstacles, p), reach)
    u, feasible = solve_qp_rows(u_nom, bar + act)
    hard_feasible = feasible
    if not feasible and obstacles:
        bar = prune_rows(barrier_rows(own, neighbours, hard, p), reach)
        u, hard_feasible = solve_qp_rows(u_nom, bar + act)
        feasible = False
    v, w = to_unicycle(th, u, p.point_ahead_m)
    modified = math.hypot(u[0] - u_nom[0], u[1] - u_nom[1]) > 1e-6
    return SafeCommand(u, v, w, modified, feasible, hard_feasible)
