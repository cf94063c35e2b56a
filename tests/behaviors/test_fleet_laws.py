"""Control laws: the 2-D QP against scipy, the barrier invariant, encirclement and formation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from qbotd.behaviors.barrier import (
    Obstacle,
    SafetyParams,
    actuator_constraints,
    point_ahead,
    safe_unicycle_command,
    solve_qp_2d,
    to_unicycle,
)
from qbotd.behaviors.encircle import (
    EncircleParams,
    encircle_velocity,
    hold_range_velocity,
    ring_gaps,
    spacing_errors_rad,
)
from qbotd.behaviors.formation import FormationParams, formation_velocity, offsets
from qbotd.core.kinematics import body_to_wheels
from qbotd.testing.fleet import configured_fleet_settings

finite = st.floats(-3, 3, allow_nan=False)


@settings(max_examples=80, deadline=None)
@given(u=st.tuples(finite, finite), rows=st.lists(st.tuples(finite, finite, st.floats(0.01, 2)), min_size=1, max_size=8))
def test_qp_matches_scipy_on_problems_that_contain_zero(u: tuple[float, float], rows: list[tuple[float, float, float]]) -> None:
    a = np.array([[r[0], r[1]] for r in rows])
    b = np.array([r[2] for r in rows])
    sol, feasible = solve_qp_2d(u, a, b)
    assert feasible  # b > 0: u = 0 is always feasible
    assert np.all(a @ np.array(sol) <= b + 1e-6)
    ref = minimize(lambda x: float(np.sum((x - np.array(u)) ** 2)), np.zeros(2), method="SLSQP",
                   constraints=[{"type": "ineq", "fun": lambda x: b - a @ x}], options={"ftol": 1e-12})
    assert float(np.sum((np.array(sol) - u) ** 2)) <= float(np.sum((ref.x - u) ** 2)) + 1e-6


def test_qp_reports_infeasible() -> None:
    a = np.array([[1.0, 0.0], [-1.0, 0.0]])
    b = np.array([-1.0, -1.0])  # x <= -1 and x >= 1
    assert solve_qp_2d((0.0, 0.0), a, b) == ((0.0, 0.0), False)


def test_point_ahead_mapping_is_exact_single_integrator() -> None:
    theta, d = 0.7, 0.1
    u = (0.2, -0.15)
    v, w = to_unicycle(theta, u, d)
    # d/dt [x + d cos θ, y + d sin θ] = [v cos θ − d ω sin θ, v sin θ + d ω cos θ]
    got = (v * math.cos(theta) - d * w * math.sin(theta), v * math.sin(theta) + d * w * math.cos(theta))
    assert got == pytest.approx(u)


@settings(max_examples=60, deadline=None)
@given(theta=st.floats(-math.pi, math.pi), u=st.tuples(finite, finite))
def test_safe_command_respects_wheel_limits(theta: float, u: tuple[float, float]) -> None:
    p = SafetyParams()
    cmd = safe_unicycle_command((0.0, 0.0, theta), u, [], [], p)
    left, right = body_to_wheels(cmd.linear_mps, cmd.angular_radps, p.wheel_base_m)
    assert max(abs(left), abs(right)) <= p.max_wheel_speed_mps + 1e-6
    assert abs(cmd.angular_radps) <= p.max_angular_speed_radps + 1e-6
    a, b = actuator_constraints(theta, p)
    assert np.all(a @ np.array(cmd.u) <= b + 1e-6)


def _rollout(seed: int, n: int, steps: int, dt: float = 0.02) -> float:
    """Unicycles driven straight at each other through the safety layer; returns min distance."""
    rng = np.random.default_rng(seed)
    p = SafetyParams()
    poses = [(float(x), float(y), float(t)) for x, y, t in zip(rng.uniform(-2, 2, n), rng.uniform(-2, 2, n), rng.uniform(-3, 3, n))]
    # spread the start so nobody begins inside the safety set
    poses = [(2.0 * math.cos(2 * math.pi * k / n), 2.0 * math.sin(2 * math.pi * k / n), poses[k][2]) for k in range(n)]
    goals = [(-x, -y) for x, y, _ in poses]  # everyone wants to cross the centre
    ball = Obstacle(0.3, -0.2, 0.0, 0.0)
    worst = math.inf
    for _ in range(steps):
        new = []
        for i, (x, y, th) in enumerate(poses):
            px, py = point_ahead(x, y, th, p.point_ahead_m)
            u_nom = (goals[i][0] - px, goals[i][1] - py)
            others = [point_ahead(ox, oy, oth, p.point_ahead_m) for ox, oy, oth in poses[:i] + poses[i + 1 :]]
            cmd = safe_unicycle_command((x, y, th), u_nom, others, [ball], p)
            new.append((x + cmd.linear_mps * math.cos(th) * dt, y + cmd.linear_mps * math.sin(th) * dt, th + cmd.angular_radps * dt))
        poses = new
        for i in range(n):
            assert math.hypot(poses[i][0] - ball.x_m, poses[i][1] - ball.y_m) >= p.target_clearance_m - 1e-3
            for j in range(i):
                worst = min(worst, math.hypot(poses[i][0] - poses[j][0], poses[i][1] - poses[j][1]))
    return worst


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_barrier_keeps_crossing_robots_apart(seed: int) -> None:
    assert _rollout(seed, 5, 300) >= SafetyParams().safety_distance_m


def test_without_barrier_the_same_scenario_collides() -> None:
    """The scenario above is a real test: the nominal commands alone bring robots together."""
    n, dt = 5, 0.02
    pts = [np.array([2.0 * math.cos(2 * math.pi * k / n), 2.0 * math.sin(2 * math.pi * k / n)]) for k in range(n)]
    goals = [-q for q in pts]
    worst = math.inf
    for _ in range(300):
        pts = [q + dt * np.clip(g - q, -0.5, 0.5) for q, g in zip(pts, goals)]
        worst = min(worst, min(float(np.linalg.norm(pts[i] - pts[j])) for i in range(n) for j in range(i)))
    assert worst < 0.2


def test_ring_gaps() -> None:
    assert ring_gaps(0.0, []) == (2 * math.pi, 2 * math.pi)
    ahead, behind = ring_gaps(0.0, [math.pi / 2, -math.pi / 4])
    assert ahead == pytest.approx(math.pi / 2) and behind == pytest.approx(math.pi / 4)


@pytest.mark.parametrize("n", [2, 3, 5])
def test_encirclement_converges_to_equal_spacing(n: int) -> None:
    rng = np.random.default_rng(n)
    target = (0.5, -0.3)
    pts = [(target[0] + float(r) * math.cos(a), target[1] + float(r) * math.sin(a))
           for r, a in zip(rng.uniform(0.5, 2.5, n), rng.uniform(-0.5, 0.5, n))]  # bunched on one side
    p = EncircleParams(radius_m=1.0, angular_speed_radps=0.2)
    for _ in range(3000):
        pts = [(q[0] + 0.01 * u[0], q[1] + 0.01 * u[1]) for q, u in
               ((q, encircle_velocity(q, pts[:i] + pts[i + 1 :], target, (0.0, 0.0), p)) for i, q in enumerate(pts))]
    for q in pts:
        assert math.hypot(q[0] - target[0], q[1] - target[1]) == pytest.approx(1.0, abs=0.03)
    assert max(spacing_errors_rad(target, pts)) < math.radians(2)


def test_formation_reaches_shape_around_anchor() -> None:
    p = FormationParams(shape="triangle", spacing_m=0.8)
    pos = {"a": (0.0, 0.0), "b": (2.0, 1.0), "c": (-1.0, 3.0)}
    anchor = (1.0, 1.0)
    for _ in range(3000):
        pos = {k: (v[0] + 0.01 * u[0], v[1] + 0.01 * u[1]) for k, v in pos.items()
               for u in [formation_velocity(k, pos, p, anchor)]}
    slots = offsets("triangle", 3, 0.8)
    for k, rid in enumerate(sorted(pos)):
        assert pos[rid][0] == pytest.approx(anchor[0] + slots[k][0], abs=0.02)
        assert pos[rid][1] == pytest.approx(anchor[1] + slots[k][1], abs=0.02)
    d = [math.dist(pos["a"], pos["b"]), math.dist(pos["b"], pos["c"]), math.dist(pos["a"], pos["c"])]
    assert d == pytest.approx([0.8, 0.8, 0.8], abs=0.03)


# -- the camera-aware unicycle mapping (behaviors.fleet_modes) ---------------------------------

from qbotd.behaviors.fleet_modes import FleetController, FleetInputs, FleetSettings  # noqa: E402
from qbotd.core.geometry import Pose2D  # noqa: E402
from qbotd.core.views import EstimateView, PeerView  # noqa: E402


def _alone(controller: FleetController, theta: float) -> float:
    """ω commanded to a robot alone at (2, 0) with heading ``theta``, a still target at the origin
    (the law asks for full speed straight at the ring, direction π)."""
    est = EstimateView(0.0, 0.0, 0.0, last_update_s=0.0)
    out = controller.step(FleetInputs("qbot1", 0.0, Pose2D(2.0, 0.0, theta), [], est))
    return out.command.angular_radps


def test_yaw_rate_is_capped_so_the_base_can_stop_on_the_heading() -> None:
    e = 0.3  # heading 0.3 rad off the direction of travel; 0.4 m/s leaves the wheels room to turn
    slow = EncircleParams(max_speed_mps=0.4)
    capped = _alone(FleetController("encircle", FleetSettings(slow, braking_accel_radps2=0.5, min_turn_cap_radps=0.3)), math.pi - e)
    free = _alone(FleetController("encircle", FleetSettings(slow, braking_accel_radps2=0.0)), math.pi - e)
    assert abs(free) > 1.0  # the point-ahead map alone: |u|·sin(e)/d (and the wheels)
    assert abs(capped) <= math.sqrt(2.0 * 0.5 * e) + 0.01  # ω² ≤ 2·α·e (e of the final u): no overshoot
    assert abs(capped) > 0.5
    assert capped * free > 0.0  # same direction, just slower


def test_reverse_heading_is_turned_out_of_the_unstable_equilibrium() -> None:
    # Just switched to reverse while facing the direction of travel: the point behind moves with u,
    # and the point-ahead map alone gives ω = 0 there (an unstable equilibrium).
    settings = FleetSettings(look_when_older_s=1e9)  # no direction switch during the test
    aligned = FleetController("encircle", settings)
    aligned.reverse = True
    plain = FleetController("encircle", FleetSettings(look_when_older_s=1e9, align_gain=0.0))
    plain.reverse = True
    assert abs(_alone(plain, math.pi)) < 1e-6
    assert abs(_alone(aligned, math.pi)) > 1.0  # what the wheels allow next to v = 0.63 m/s


def test_reverses_to_look_only_while_the_estimate_is_young() -> None:
    """The target behind the direction of travel: a young estimate (turn rate not learnt) makes
    the robot drive backward so its camera faces the target; a mature one (tracked longer than
    ``forward_after_s``) keeps it driving forward and coasting."""

    def reversed_after_step(started_s: float) -> bool:
        ctrl = FleetController("encircle", FleetSettings(min_dwell_s=0.0))
        # Robot inside the ring at (0.8, 0), heading +x: the law drives it outward, away from the
        # still target at the origin, which is then behind the direction of travel.
        est = EstimateView(20.0, 0.0, 0.0, last_update_s=20.0, started_s=started_s)
        ctrl.step(FleetInputs("qbot1", 20.0, Pose2D(0.8, 0.0, 0.0), [], est))
        return ctrl.reverse

    assert reversed_after_step(started_s=19.0)
    assert not reversed_after_step(started_s=5.0)


def test_hold_range_is_the_radial_part_of_the_ring_law_only() -> None:
    p = EncircleParams(radius_m=1.0, radial_gain=1.0, max_speed_mps=0.45)
    # 1.3 m out on +x, the target moving sideways (+y) and away (+x): no tangential term at all,
    # the radial feed-forward plus k_rho (r_d - rho).
    ux, uy = hold_range_velocity((1.3, 0.0), (0.0, 0.0), (0.1, 0.3), p)
    assert uy == 0.0 and ux == pytest.approx(0.1 - 0.3)
    ux, uy = hold_range_velocity((0.0, 3.0), (0.0, 0.0), (0.0, 0.0), p)  # far: saturated, inward
    assert ux == 0.0 and uy == pytest.approx(-0.45)
    assert hold_range_velocity((0.0, 0.0), (0.0, 0.0), (0.2, 0.0), p) == (0.0, 0.0)  # on top: no direction


def test_while_acquiring_the_robot_holds_range_facing_the_target() -> None:
    """On the ring with the target 90° to its left and a peer 92° behind it: with a young
    estimate the robot stays put and turns its camera to the target (the ring law waits); with a
    mature one the spacing law drives it along the ring, away from the peer."""
    peer = PeerView("qbot2", 20.0, math.cos(-1.6), math.sin(-1.6), math.pi / 2, 0.0, 0.0, 0.08)

    def command(started_s: float) -> tuple[float, float]:
        ctrl = FleetController("encircle", FleetSettings())
        est = EstimateView(20.0, 0.0, 0.0, last_update_s=20.0, started_s=started_s)
        out = ctrl.step(FleetInputs("qbot1", 20.0, Pose2D(1.0, 0.0, math.pi / 2), [peer], est))
        return out.command.linear_mps, out.command.angular_radps

    v, w = command(started_s=18.0)
    assert abs(v) < 0.02 and w > 0.5
    v_ring, _ = command(started_s=0.0)
    assert v_ring > 0.2


@pytest.mark.slow
@pytest.mark.parametrize("seed", [10, 29, 45])
def test_acquiring_first_keeps_the_robots_off_the_moving_ball(seed: int) -> None:
    """Seeds on which robots sent straight to the ring drove into the circling ball in the first
    10 s (with ``acquire_s = 0`` each has a contact): the filter had 1–2 s of one robot's data and
    nobody saw the ball for 3–5 s.  Acquiring first, every camera stays on it."""
    from qbotd.sim.fleet import FleetSim, SimOptions

    r = FleetSim(SimOptions(seed=seed, duration_s=32.0, settle_s=20.0), configured_fleet_settings()).run()
    assert r.collision_kinds.get("robot_target", 0) == 0
    assert r.min_target_distance_m > 0.45
    assert r.target_estimate_error_rms_m < 0.05


def test_turn_rate_of_the_ring_is_fed_forward() -> None:
    """A robot on the ring of a target moving on a circle: the commanded direction turns with the
    target's velocity; after a few steps ω carries that rate even with no heading error."""
    ctrl = FleetController("encircle", FleetSettings(gaze_gain=0.0))
    plain = FleetController("encircle", FleetSettings(gaze_gain=0.0, turn_ff_tau_s=0.0))
    w_ff = w_plain = 0.0
    for k in range(60):
        t = k * 0.02
        a = 0.5 * t  # target velocity direction turning at 0.5 rad/s
        vx, vy = -0.3 * math.sin(a), 0.3 * math.cos(a)
        est = EstimateView(t, 0.0, 0.0, vx, vy, last_update_s=t)
        pose = Pose2D(1.0 + 0.3 * t * 0.0, 0.0, math.atan2(vy, vx))  # heading along the travel
        w_ff = ctrl.step(FleetInputs("qbot1", t, pose, [], est)).command.angular_radps
        w_plain = plain.step(FleetInputs("qbot1", t, pose, [], est)).command.angular_radps
    assert w_ff - w_plain == pytest.approx(0.5, abs=0.1)


# -- the moving-ball scenario (issue 6's default), fast engine ---------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_moving_ball_encirclement_accuracy(seed: int) -> None:
    """3 robots, r_d = 1 m, ball circling at 0.3 m/s, vision noise: issue 6's targets (fast
    engine, 32 s, settled after 20 s; seeds 0–2 give radius RMS 0.029–0.032 m, spacing ≤ 3.5°,
    estimate ≤ 0.017 m — the engine is deterministic per seed; with the classic filter
    0.032–0.033 m, ≤ 3.4°, ≤ 0.023 m).  Not every seed meets them (docs/fleet.md, "Against the
    targets"); with reverse switches all run long, the ring was 0.12–0.14 m / 10–26°."""
    from qbotd.sim.fleet import FleetSim, SimOptions

    r = FleetSim(SimOptions(seed=seed, duration_s=32.0, settle_s=20.0), configured_fleet_settings()).run()
    assert r.collisions == 0
    assert r.min_separation_m >= 0.45
    assert r.radius_error_rms_m <= 0.05
    assert r.spacing_error_max_deg <= 5.0
    assert r.target_estimate_error_rms_m <= 0.05


@pytest.mark.slow
def test_a_start_with_every_camera_facing_away_still_closes_the_ring_within_the_settling_time() -> None:
    """Seed 295 starts with no robot seeing the ball: at the old 0.6 rad/s search the first
    sighting came at ~7.7 s and the ring closed at 21 s (15.6° in the settled window); the
    configured 1.0 rad/s (robot.toml ``control.search_rate_radps``) finds it in time."""
    from dataclasses import replace

    from qbotd.sim.fleet import FleetSim, SimOptions

    settings = configured_fleet_settings()
    assert settings.search_rate_radps == pytest.approx(1.0)
    r = FleetSim(SimOptions(seed=295), settings).run()
    assert r.spacing_error_max_deg <= 5.0 and r.radius_error_rms_m <= 0.05 and r.collisions == 0
    slow = FleetSim(SimOptions(seed=295), replace(settings, search_rate_radps=0.6)).run()
    assert slow.spacing_error_max_deg > 5.0
