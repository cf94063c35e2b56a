"""The safety QP's fast path: plain-float solver and row pruning give the numpy solver's answer.

``solve_qp_rows`` replaced a vectorised numpy solver (same candidates, order and tolerances);
``prune_rows`` drops barrier rows that cannot bind inside the actuator limits before the O(m²)
vertex enumeration.  Both must leave the optimum unchanged: pruned vs unpruned bit for bit,
floats vs the numpy reference (kept here) to rounding, and both against scipy's SLSQP.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from qbotd.behaviors.barrier import (
    Obstacle,
    Row,
    SafetyParams,
    actuator_rows,
    barrier_rows,
    point_ahead,
    prune_rows,
    safe_unicycle_command,
    solve_qp_rows,
    speed_reach_mps,
)

Matrix = npt.NDArray[np.float64]


def numpy_reference_qp(u_nom: tuple[float, float], a: Matrix, b: Matrix) -> tuple[tuple[float, float], bool]:
    """The solver as it was before the float rewrite (vectorised numpy), for comparison."""
    u0 = np.asarray(u_nom, dtype=float)
    if a.shape[0] == 0 or bool(np.all(a @ u0 <= b + 1e-9)):
        return (float(u0[0]), float(u0[1])), True
    norms2 = np.einsum("ij,ij->i", a, a)
    ok = norms2 > 1e-18
    a, b, norms2 = a[ok], b[ok], norms2[ok]
    excess = a @ u0 - b
    projections = u0 - (excess / norms2)[:, None] * a
    violated = excess > 1e-9
    proj_ok = np.all(projections @ a.T <= b[None, :] + 1e-7 * (1.0 + np.abs(b[None, :])), axis=1)
    direct = np.flatnonzero(violated & proj_ok)
    if direct.size:
        return (float(projections[direct[0]][0]), float(projections[direct[0]][1])), True
    cands = [projections]
    m = a.shape[0]
    if m >= 2:
        i, j = np.triu_indices(m, 1)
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


def _arrays(rows: list[Row]) -> tuple[Matrix, Matrix]:
    arr = np.array(rows, dtype=float).reshape(-1, 3)
    return arr[:, :2], arr[:, 2]


@dataclass(frozen=True)
class Problem:
    """One robot's safety QP as the fleet builds it."""

    pose: tuple[float, float, float]
    u: tuple[float, float]
    neighbours: list[tuple[float, float]]
    target: tuple[float, float, float, float] | None
    reverse: bool
    turn_cap: float

    @property
    def params(self) -> SafetyParams:
        return SafetyParams(point_ahead_m=-0.08 if self.reverse else 0.08, max_angular_speed_radps=self.turn_cap)

    @property
    def obstacles(self) -> list[Obstacle]:
        return [] if self.target is None else [Obstacle(*self.target)]

    def rows(self, with_obstacles: bool = True) -> tuple[list[Row], list[Row]]:
        """(barrier rows, actuator rows)."""
        x, y, th = self.pose
        p = self.params
        own = point_ahead(x, y, th, p.point_ahead_m)
        bar = barrier_rows(own, self.neighbours, self.obstacles if with_obstacles else [], p)
        return bar, actuator_rows(th, p)


coord = st.floats(-3.0, 3.0, allow_nan=False)
problems = st.builds(
    Problem,
    pose=st.tuples(coord, coord, st.floats(-math.pi, math.pi)),
    u=st.tuples(st.floats(-0.8, 0.8), st.floats(-0.8, 0.8)),
    neighbours=st.lists(st.tuples(coord, coord), max_size=20),
    target=st.one_of(st.none(), st.tuples(coord, coord, st.floats(-0.4, 0.4), st.floats(-0.4, 0.4))),
    reverse=st.booleans(),
    turn_cap=st.sampled_from([3.0, 1.5, 0.8]),
)


@settings(max_examples=400, deadline=None)
@given(problem=problems)
def test_pruned_rows_never_change_the_optimum(problem: Problem) -> None:
    """Bit for bit: the solver on all rows and on the pruned rows returns the same point."""
    bar, act = problem.rows()
    full = solve_qp_rows(problem.u, bar + act)
    pruned = solve_qp_rows(problem.u, prune_rows(bar, speed_reach_mps(problem.params) + 1e-3) + act)
    assert pruned == full


@settings(max_examples=300, deadline=None)
@given(problem=problems)
def test_float_solver_matches_the_numpy_solver(problem: Problem) -> None:
    bar, act = problem.rows()
    got, ok = solve_qp_rows(problem.u, bar + act)
    want, want_ok = numpy_reference_qp(problem.u, *_arrays(bar + act))
    assert ok == want_ok
    assert math.hypot(got[0] - want[0], got[1] - want[1]) <= 1e-12


@settings(max_examples=200, deadline=None)
@given(problem=problems)
def test_safe_command_equals_the_unpruned_numpy_pipeline(problem: Problem) -> None:
    """The whole safety filter (pruning, the obstacle fallback) against the numpy solver on
    every row."""
    cmd = safe_unicycle_command(problem.pose, problem.u, problem.neighbours, problem.obstacles, problem.params)
    bar, act = problem.rows()
    want, feasible = numpy_reference_qp(problem.u, *_arrays(bar + act))
    if not feasible and problem.obstacles:
        bar, act = problem.rows(with_obstacles=False)
        want, _ = numpy_reference_qp(problem.u, *_arrays(bar + act))
        feasible = False
    assert cmd.feasible == feasible
    assert math.hypot(cmd.u[0] - want[0], cmd.u[1] - want[1]) <= 1e-12


@settings(max_examples=80, deadline=None)
@given(u=st.tuples(st.floats(-3, 3), st.floats(-3, 3)),
       rows=st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(0.01, 2)), min_size=1, max_size=10))
def test_float_solver_matches_slsqp(u: tuple[float, float], rows: list[Row]) -> None:
    sol, feasible = solve_qp_rows(u, rows)
    assert feasible  # every b > 0: u = 0 is feasible
    a, b = _arrays(rows)
    assert np.all(a @ np.array(sol) <= b + 1e-6)
    ref = minimize(lambda x: float(np.sum((x - np.array(u)) ** 2)), np.zeros(2), method="SLSQP",
                   constraints=[{"type": "ineq", "fun": lambda x: b - a @ x}], options={"ftol": 1e-12})
    assert float(np.sum((np.array(sol) - u) ** 2)) <= float(np.sum((ref.x - u) ** 2)) + 1e-6


@given(theta=st.floats(-math.pi, math.pi), reverse=st.booleans(), cap=st.floats(0.2, 6.0),
       wheel=st.floats(0.1, 1.0))
@settings(max_examples=60, deadline=None)
def test_speed_reach_is_the_largest_speed_the_actuator_rows_allow(theta: float, reverse: bool, cap: float, wheel: float) -> None:
    """Pruning is exact only if no u inside the actuator rows is faster than this bound; and the
    bound is attained (so it prunes as much as it can)."""
    p = SafetyParams(point_ahead_m=-0.08 if reverse else 0.08, max_angular_speed_radps=cap, max_wheel_speed_mps=wheel)
    a, b = _arrays(actuator_rows(theta, p))
    reach = speed_reach_mps(p)
    vertices = []  # the polygon's vertices: feasible intersections of two rows' lines
    for i in range(len(b)):
        for j in range(i + 1, len(b)):
            m = np.array([a[i], a[j]])
            if abs(np.linalg.det(m)) > 1e-9:
                v = np.linalg.solve(m, [b[i], b[j]])
                if np.all(a @ v <= b + 1e-9):
                    vertices.append(float(np.hypot(*v)))
    assert len(vertices) >= 4
    assert max(vertices) == pytest.approx(reach, abs=1e-9)  # ‖u‖ is convex: its max is at a vertex


def test_pruning_removes_far_neighbours() -> None:
    """The point of pruning: in a crowd only the neighbours that can bind stay."""
    p = SafetyParams()
    own = (0.0, 0.0)
    near = [(0.7, 0.0), (0.0, -0.8)]
    far = [(2.0 * math.cos(a), 2.0 * math.sin(a)) for a in np.linspace(0, 2 * math.pi, 20, endpoint=False)]
    rows = barrier_rows(own, near + far, [], p)
    kept = prune_rows(rows, speed_reach_mps(p) + 1e-3)
    assert len(rows) == 22 and len(kept) == 2
    assert kept == rows[:2]
