"""Tracking laws against theory: DFL accuracy, ZOH vs solve_ivp, designed poles, global convergence,
saturation and feasibility, NaN guards and rejected parameters."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from qbotd.behaviors.tracking import (
    DflGains,
    DynamicFeedbackLinearization,
    LinearGains,
    NonlinearGains,
    TrajectoryTracker,
    linear_law,
    make_controller,
    nonlinear_law,
    tracking_error,
)
from qbotd.behaviors.trajectories import Circle, FigureEight, ReferenceState, Trajectory
from qbotd.core.commands import STOP
from qbotd.core.geometry import Pose2D
from qbotd.core.robot import DriverLimits
from qbotd.sim.track import (
    ERROR_GRID,
    TrackConfig,
    convergence_time,
    decay_rate,
    metrics,
    region_of_attraction,
    run_continuous,
    run_discrete,
    start_with_error,
)

SEED_REFS: list[Trajectory] = [Circle(), FigureEight()]
FREE = DriverLimits(max_wheel_speed_mps=100.0, max_angular_speed_radps=1000.0)


pose_with_error = start_with_error


@pytest.mark.parametrize("traj", SEED_REFS, ids=["circle", "figure8"])
def test_dfl_reaches_sub_millimetre_from_the_seed_pose(traj: Trajectory) -> None:
    # The daemon's plant: 50 Hz, wheel saturation and acceleration limits on.
    config = TrackConfig(traj, "dfl", duration_s=40.0)
    report = metrics(config, run_discrete(config))
    assert report["rms_window_s"] == [20.0, 40.0]
    assert report["rms_error_m"] < 1e-3 and report["final_error_m"] < 1e-3
    assert report["max_error_m"] > 1.0  # it really started far away (seed pose)
    assert report["convergence_time_s"] is not None and report["convergence_time_s"] < 15.0


@pytest.mark.parametrize(("traj", "controller"), list(itertools.product(SEED_REFS, ["dfl", "linear", "nonlinear"])))
def test_discrete_loop_agrees_with_solve_ivp(traj: Trajectory, controller: str) -> None:
    config = TrackConfig(traj, controller, duration_s=30.0, accel_limits=False)
    report = metrics(config, run_discrete(config), run_continuous(config))
    assert report["reference_max_deviation_m"] < 5e-3
    assert report["reference_final_error_m"] < 1e-6


def test_zero_order_hold_compensation_is_what_makes_the_loop_exact() -> None:
    on = TrackConfig(FigureEight(), "dfl", duration_s=30.0, accel_limits=False)
    off = TrackConfig(FigureEight(), "dfl", duration_s=30.0, accel_limits=False, zoh_compensation=False)
    reference = run_continuous(on)
    with_comp, without = metrics(on, run_discrete(on), reference), metrics(off, run_discrete(off), reference)
    assert without["rms_error_m"] > 1e-3 > 1e-4 > with_comp["rms_error_m"]
    assert without["reference_max_deviation_m"] > 5e-3 > with_comp["reference_max_deviation_m"]


def _closed_loop_jacobian(law: str, ref: ReferenceState, zeta: float, a: float) -> np.ndarray:
    """Numerical Jacobian at e = 0 of the exact error dynamics under the law (frozen reference)."""

    def f(e: np.ndarray) -> np.ndarray:
        traj_pose = Pose2D(ref.x_m, ref.y_m, ref.theta_rad)
        th = traj_pose.theta_rad - e[2]
        pose = Pose2D(ref.x_m - (math.cos(th) * e[0] - math.sin(th) * e[1]), ref.y_m - (math.sin(th) * e[0] + math.cos(th) * e[1]), th)
        cmd = linear_law(pose, ref, LinearGains(zeta, a)) if law == "linear" else nonlinear_law(pose, ref, NonlinearGains(zeta, 3.0))
        v, w = cmd.linear_mps, cmd.angular_radps
        return np.array([w * e[1] - v + ref.speed_mps * math.cos(e[2]), ref.speed_mps * math.sin(e[2]) - w * e[0], ref.angular_radps - w])

    h = 1e-6
    return np.column_stack([(f(h * col) - f(-h * col)) / (2 * h) for col in np.eye(3)])


@pytest.mark.parametrize(("zeta", "a"), [(0.7, 1.0), (0.3, 2.0), (0.9, 0.5)])
@pytest.mark.parametrize("t", [0.0, 3.0, 7.5, 11.0])
def test_linear_gains_place_the_designed_poles(zeta: float, a: float, t: float) -> None:
    ref = FigureEight().at(t)  # v_d and ω_d vary along it; the frozen design holds at every t
    eig = np.sort_complex(np.linalg.eigvals(_closed_loop_jacobian("linear", ref, zeta, a)))
    wanted = np.sort_complex(np.roots(np.polymul([1, 2 * zeta * a], [1, 2 * zeta * a, a * a])))
    assert np.allclose(eig, wanted, atol=1e-5)


def test_error_envelope_decays_at_zeta_a() -> None:
    # Small initial errors on the circle (a time-invariant linearization): the slowest designed
    # mode is exp(−ζat).  Tolerance: fitted rate within ±10 % of ζa; envelope ≤ 3.5·‖e0‖·exp(−ζat).
    zeta, a = 0.7, 1.0
    for controller, err in itertools.product(["linear", "dfl"], [(0.05, 0, 0), (0, 0.05, 0), (0, 0, 0.1)]):
        config = TrackConfig(Circle(), controller, duration_s=25.0, accel_limits=False, start=pose_with_error(Circle(), *err))
        run = run_discrete(config)
        full = np.sqrt(run.error_m**2 + run.heading_error_rad**2)
        rate = decay_rate(run.t_s, full, 2.0, 20.0)
        assert abs(rate - zeta * a) < 0.1 * zeta * a, (controller, err, rate)
        assert np.all(full <= 3.5 * full[0] * np.exp(-zeta * a * run.t_s) + 1e-9), (controller, err)


def _lyapunov(traj: Trajectory, run: object, b: float) -> np.ndarray:
    e = np.array([tracking_error(Pose2D(x, y, th), traj.at(t)) for t, x, y, th in zip(run.t_s, run.x_m, run.y_m, run.theta_rad)])  # type: ignore[attr-defined]
    return np.asarray(b / 2 * (e[:, 0] ** 2 + e[:, 1] ** 2) + e[:, 2] ** 2 / 2)


@pytest.mark.slow
def test_nonlinear_law_converges_globally_and_keeps_its_lyapunov_certificate() -> None:
    # From every corner of (±1 m, ±1 m, ±π/2) and from far lateral errors the nonlinear law's
    # V = b/2 (e1² + e2²) + e3²/2 never increases (V̇ = −k1 b e1² − k3 e3²).  The linear law has no
    # such certificate: from (0, −5 m, 2 rad) V grows, because its k2 e2 term lacks sin(e3)/e3.
    traj = Circle()
    starts = [*itertools.product([-1.0, 1.0], [-1.0, 1.0], [-math.pi / 2, math.pi / 2]), (0.0, -5.0, 2.0), (0.0, 5.0, -2.0)]
    for e in starts:
        config = TrackConfig(traj, "nonlinear", duration_s=20.0, rate_hz=25.0, limits=FREE, accel_limits=False, start=pose_with_error(traj, *e))
        run = run_continuous(config)
        v = _lyapunov(traj, run, 3.0)
        assert np.max(np.diff(v)) <= 1e-9 * v[0], e
        assert run.error_m[-1] < 1e-4, e
    config = TrackConfig(traj, "linear", duration_s=10.0, rate_hz=25.0, limits=FREE, accel_limits=False, start=pose_with_error(traj, 0.0, -5.0, 2.0))
    v = _lyapunov(traj, run_continuous(config), 3.0)
    assert np.max(np.diff(v)) > 1e-3


@pytest.mark.parametrize("traj", SEED_REFS, ids=["circle", "figure8"])
def test_large_initial_errors_on_the_real_base(traj: Trajectory) -> None:
    # Saturated, acceleration-limited plant; ±1 m and ±π/2 at every corner.
    for e in itertools.product([-1.0, 1.0], [-1.0, 1.0], [-math.pi / 2, math.pi / 2]):
        for controller in ("nonlinear", "dfl"):
            config = TrackConfig(traj, controller, duration_s=40.0, start=pose_with_error(traj, *e))
            report = metrics(config, run_discrete(config))
            assert report["final_error_m"] < 1e-3, (controller, e)
            assert report["max_wheel_speed_mps"] <= config.limits.max_wheel_speed_mps


def test_saturated_runs_converge_and_never_exceed_the_wheel_limit() -> None:
    slow_base = DriverLimits(max_wheel_speed_mps=0.6)
    for controller in ("dfl", "linear", "nonlinear"):
        config = TrackConfig(Circle(), controller, duration_s=40.0, limits=slow_base)
        run = run_discrete(config)
        report = metrics(config, run)
        assert report["feasible"] and report["saturated_fraction"] > 0.05
        assert np.max(np.maximum(np.abs(run.left_mps), np.abs(run.right_mps))) <= 0.6
        assert report["final_error_m"] < 1e-3, controller


def test_infeasible_reference_is_reported() -> None:
    config = TrackConfig(Circle(radius_m=2.0, gamma_radps=0.5), "dfl", duration_s=20.0)
    run = run_discrete(config)
    report = metrics(config, run)
    assert not report["feasible"] and "1.059 m/s" in report["feasibility"]["reason"]
    assert report["convergence_time_s"] is None
    assert np.max(np.maximum(np.abs(run.left_mps), np.abs(run.right_mps))) <= config.limits.max_wheel_speed_mps


def test_seed_wall_avoidance_in_a_circular_chamber() -> None:
    # Seed Fig. 3: a robot at (1.5, 1.5, π/2) inside a 2.5 m chamber follows the 1 m circle and
    # never touches the wall (robot radius included).
    for controller in ("dfl", "linear", "nonlinear"):
        config = TrackConfig(Circle(), controller, duration_s=30.0, chamber_radius_m=2.5)
        report = metrics(config, run_discrete(config))
        assert not report["wall_contact"] and report["min_wall_clearance_m"] > 0.05, controller
    tight = TrackConfig(Circle(), "dfl", duration_s=30.0, chamber_radius_m=2.3)
    assert metrics(tight, run_discrete(tight))["wall_contact"]


def test_convergence_time_definition() -> None:
    t = np.arange(6.0)
    assert convergence_time(t, np.array([1, 0.5, 0.001, 0.02, 0.001, 0.0])) == 4.0
    assert convergence_time(t, np.array([1, 0, 0, 0, 0, 0.5])) is None
    assert convergence_time(t, np.zeros(6)) == 0.0


poses = st.builds(Pose2D, st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-1e3, 1e3))
maybe_nan = st.floats(allow_nan=True, allow_infinity=True)


@given(pose=poses | st.builds(Pose2D, maybe_nan, maybe_nan, maybe_nan), t=maybe_nan, dt=maybe_nan)
def test_no_nan_ever_reaches_the_wheels(pose: Pose2D, t: float, dt: float) -> None:
    for name in ("dfl", "linear", "nonlinear"):
        tracker = TrajectoryTracker(FigureEight(), make_controller(name, 0.7), DriverLimits())
        for _ in range(3):
            out = tracker.step(pose, t, dt)
            assert out.command.is_finite() and math.isfinite(out.left_mps) and math.isfinite(out.right_mps)
            assert max(abs(out.left_mps), abs(out.right_mps)) <= 0.7


def test_dfl_guards_the_xi_singularity() -> None:
    dfl = DynamicFeedbackLinearization(DflGains(), xi_max_mps=0.7)
    standing = ReferenceState(0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # v_d = 0: ξ would start at 0
    dfl.reset(standing)
    assert dfl.xi_mps == pytest.approx(dfl.xi_min_mps)
    for _ in range(200):
        cmd = dfl.step(Pose2D(0.0, 0.0, math.pi), standing, 0.02)  # pulls ξ toward zero and below
        assert cmd.is_finite() and abs(dfl.xi_mps) >= dfl.xi_min_mps
    command, (xi_dot,) = dfl.continuous(Pose2D(0.0, 0.0, math.pi), (0.0,), standing)
    assert command.is_finite() and math.isfinite(xi_dot)


def test_non_finite_input_gives_stop() -> None:
    ref = Circle().at(0.0)
    bad = Pose2D(math.nan, 0.0, 0.0)
    assert linear_law(bad, ref, LinearGains()) == STOP
    assert nonlinear_law(bad, ref, NonlinearGains()) == STOP
    assert DynamicFeedbackLinearization(DflGains(), 0.7).step(bad, ref, 0.02) == STOP


@pytest.mark.parametrize(
    ("build", "word"),
    [
        (lambda: LinearGains(zeta=1.0), "zeta"),
        (lambda: LinearGains(zeta=0.0), "zeta"),
        (lambda: LinearGains(a_radps=0.0), "a must be"),
        (lambda: NonlinearGains(b=0.0), "b must be"),
        (lambda: DflGains(kp1=-1.0), "kp1"),
        (lambda: TrackConfig(Circle(), rate_hz=0.0), "rate"),
        (lambda: TrackConfig(Circle(), rate_hz=-5.0), "rate"),
        (lambda: TrackConfig(Circle(), "pid"), "controller"),
        (lambda: TrackConfig(Circle(), chamber_radius_m=0.0), "chamber"),
        (lambda: linear_law(Pose2D(), ReferenceState(0, 0, 0, 0, 0, 0, 0), LinearGains()), "v_d"),
    ],
)
def test_infeasible_parameters_are_rejected_by_name(build: object, word: str) -> None:
    with pytest.raises(ValueError, match=word):
        build()  # type: ignore[operator]


TIGHT = Circle(radius_m=0.1, gamma_radps=3.0)
"""v_d = 0.3 m/s, ω_d = 3 rad/s (peak wheel 0.645 m/s: feasible): ω_d > a, so the linear design's
k2 = (a² − ω_d²)/v_d = −26.7 m⁻¹·s⁻¹ — its poles are still the designed ones, but only locally."""


@pytest.mark.parametrize("base", ["unsaturated", "real"])
def test_nonlinear_converges_from_large_errors_where_the_linear_law_is_only_local(base: str) -> None:
    # The 26 initial errors of the box (±1 m, ±1 m, ±π/2) on the tight circle: the nonlinear law
    # (Lyapunov: V̇ ≤ 0 everywhere) converges from all; the linear law from a minority unsaturated and
    # not from all on the real base — it settles on a limit cycle ≈ 0.07–0.27 m off the reference.
    if base == "real":
        config = TrackConfig(TIGHT, duration_s=60.0)
    else:
        config = TrackConfig(TIGHT, duration_s=60.0, limits=FREE, accel_limits=False)
    report = region_of_attraction(config)
    nonlinear, linear = report["controllers"]["nonlinear"], report["controllers"]["linear"]
    assert nonlinear["converged"] == len(ERROR_GRID) == 26 and not nonlinear["failed"]
    assert linear["converged"] <= (8 if base == "unsaturated" else 20)
    assert all(final > 0.05 for *_, final in linear["failed"])  # stuck, not just slow
    # Locally the linear law is fine on the same reference: errors of a few cm decay (its region
    # of attraction here is that small: from 3 cm lateral or −5 cm along it already cycles).
    for e in ((0.05, 0.0, 0.0), (0.0, 0.02, 0.0), (0.0, -0.03, 0.0), (0.0, 0.0, 0.1)):
        run = run_discrete(replace(config, controller="linear", start=start_with_error(TIGHT, *e)))
        assert run.error_m[-1] < 1e-3, e


@pytest.mark.slow
def test_linear_law_limit_cycle_is_not_a_discretisation_artefact() -> None:
    # solve_ivp, no saturation: from 0.1 m lateral error the linear law's error stops shrinking at
    # ≈ 6.6 cm for good (the second half of the run); the nonlinear law converges.
    config = TrackConfig(TIGHT, duration_s=40.0, limits=FREE, accel_limits=False, start=start_with_error(TIGHT, 0.0, 0.1, 0.0))
    linear = run_continuous(replace(config, controller="linear"))
    assert float(np.min(linear.error_m[len(linear.error_m) // 2 :])) > 0.05
    assert run_continuous(replace(config, controller="nonlinear")).error_m[-1] < 1e-4
