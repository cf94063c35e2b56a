"""The joint filter of the target and the robots' odometry errors (qbotd.estimation.cooperative).

Synthetic fleets with known odometry errors: a ball on the demo's circle, robots riding a ring
around it and seeing it in turns (as forward cameras on a ring do), one robot's gyro biased.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from qbotd.core.geometry import Pose2D
from qbotd.estimation.cooperative import CooperativeFilter, OdometryCorrection
from qbotd.estimation.target import TargetFilter, WorldObservation
from qbotd.fleet.knowledge import JointSettings
from qbotd.sim.fleet import FleetSim, SimOptions
from qbotd.testing.fleet import configured_fleet_settings


def _ball(t: float) -> tuple[float, float]:
    return 0.6 * math.cos(0.5 * t), 0.6 * math.sin(0.5 * t)


@dataclass
class _Robot:
    """A robot on the ring at ``slot_rad`` around the ball, its odometry drifting at ``bias_radps``."""

    name: str
    slot_rad: float
    bias_radps: float
    odom: tuple[float, float] = (math.nan, math.nan)
    heading_error_rad: float = 0.0
    """True − odometry heading."""

    def true_position(self, t: float) -> tuple[float, float]:
        bx, by = _ball(t)
        return bx + math.cos(self.slot_rad), by + math.sin(self.slot_rad)

    def step(self, t: float, dt: float) -> None:
        """Integrate the odometry over [t − dt, t]: every step driven with the heading off."""
        if math.isnan(self.odom[0]):
            self.odom = self.true_position(t)
            return
        (x0, y0), (x1, y1) = self.true_position(t - dt), self.true_position(t)
        self.heading_error_rad -= self.bias_radps * dt  # the gyro adds the bias to the odometry heading
        c, s = math.cos(-self.heading_error_rad), math.sin(-self.heading_error_rad)
        dx, dy = x1 - x0, y1 - y0
        self.odom = (self.odom[0] + c * dx - s * dy, self.odom[1] + s * dx + c * dy)

    def sighting(self, t: float, rng: np.random.Generator) -> WorldObservation:
        """The ball as this robot's odometry places it: q = o + R(−a)(b − p), 1 cm noise."""
        (bx, by), (px, py) = _ball(t), self.true_position(t)
        c, s = math.cos(-self.heading_error_rad), math.sin(-self.heading_error_rad)
        dx, dy = bx - px, by - py
        nx, ny = rng.normal(0.0, 0.01, 2)
        return WorldObservation(t, self.odom[0] + c * dx - s * dy + nx, self.odom[1] + s * dx + c * dy + ny,
                                1e-4, 0.0, 1e-4, self.name)


def _fly(duration_s: float = 60.0, seed: int = 3) -> tuple[CooperativeFilter, TargetFilter, list[_Robot], dict[str, list[float]]]:
    """Three robots at 120°, each seeing the ball for 2 s of every 4.5 s in turn (gaps of 1.5 s
    between them), one with a 0.05 °/s gyro bias, fed to the joint and the classic filter.

    Returns both filters, the robots and, from 20 s, the errors (m) of what the ring law uses:
    the target relative to each robot, (b̂ − p̂) against the true (b − p)."""
    rng = np.random.default_rng(seed)
    robots = [_Robot("qbot1", 0.0, 0.0), _Robot("qbot2", 2 * math.pi / 3, math.radians(0.05)),
              _Robot("qbot3", 4 * math.pi / 3, math.radians(-0.01))]
    joint, classic = CooperativeFilter("qbot1"), TargetFilter()
    errors: dict[str, list[float]] = {"joint": [], "classic": []}
    dt = 1.0 / 30.0
    for k in range(int(duration_s / dt)):
        t = k * dt
        for r in robots:
            r.step(t, dt)
            joint.move(r.name, *r.odom)
        phase = t % 4.5
        seer = robots[int(t // 4.5) % 3] if phase < 2.0 else None
        if seer is not None:
            obs = seer.sighting(t, rng)
            joint.update(obs, seer.odom)
            classic.update(obs)
        if t < 20.0:
            continue
        for name, f in (("joint", joint), ("classic", classic)):
            est = f.estimate(t)
            assert est is not None
            for r in robots:
                c = joint.correction(r.name) if name == "joint" else OdometryCorrection()
                p = c.pose(Pose2D(r.odom[0], r.odom[1], 0.0))
                (bx, by), (px, py) = _ball(t), r.true_position(t)
                errors[name].append(math.hypot((est.x_m - p.x_m) - (bx - px), (est.y_m - p.y_m) - (by - py)))
    return joint, classic, robots, errors


def _rms(values: list[float]) -> float:
    return math.sqrt(sum(v * v for v in values) / len(values))


def test_a_biased_gyro_is_learnt_and_the_target_stays_where_each_robot_needs_it() -> None:
    joint, classic, robots, errors = _fly()
    # The heading errors relative to the unbiased robot: 3.0° and −0.6° true after 60 s.
    a1 = joint.correction("qbot1").dtheta_rad
    for r in robots[1:]:
        learnt = math.degrees(joint.correction(r.name).dtheta_rad - a1)
        assert learnt == pytest.approx(math.degrees(r.heading_error_rad), abs=0.75)
    # What the ring law uses: the classic filter's target is off by the biased robot's drift.
    assert _rms(errors["joint"]) < 0.02
    assert _rms(errors["classic"]) > 2.0 * _rms(errors["joint"])
    # The turn rate the coasts between sightings run on (the ball turns at 0.5 rad/s).
    assert joint.turn_rate_radps == pytest.approx(0.5, abs=0.015)


def test_a_jump_in_a_robots_odometry_restarts_its_error_from_the_prior() -> None:
    joint, _, robots, _ = _fly(30.0)
    assert abs(joint.correction("qbot2").dtheta_rad) > math.radians(0.5)
    x, y = robots[1].odom
    joint.move("qbot2", x + 2.0, y)  # re-placed, or restarted at its start pose
    assert joint.correction("qbot2") == OdometryCorrection()
    assert joint.heading_std_rad("qbot2") == pytest.approx(math.radians(1.0))


def test_late_outlying_and_garbage_sightings_follow_the_classic_policy() -> None:
    joint, _, _, _ = _fly(20.0)
    kept = joint.correction("qbot2")
    updates, rejected, started = joint.updates, joint.rejected, joint.started_s
    t = joint.t_s
    assert not joint.update(WorldObservation(t - 1.0, 0.0, 0.0, 1e-4, 0.0, 1e-4, "qbot2"), (1.0, 0.0))
    assert joint.ignored_late == 1
    assert not joint.update(WorldObservation(t, math.nan, 0.0, 1e-4, 0.0, 1e-4, "qbot2"), (1.0, 0.0))
    far = [WorldObservation(t + 0.01 * k, 3.0, 3.0, 1e-4, 0.0, 1e-4, "qbot2") for k in range(8)]
    used = [joint.update(obs, (2.0, 2.0)) for obs in far]
    assert used == [False] * 7 + [True]  # gated eight times in a row: the eighth restarts the target there
    assert joint.rejected == rejected + 8 and joint.updates == updates + 1 and joint.started_s > started
    # The restart is the target's: the robots' errors are kept.
    assert abs(kept.dtheta_rad) > math.radians(0.3)
    assert joint.correction("qbot2").dtheta_rad == pytest.approx(kept.dtheta_rad, abs=1e-4)  # drifting on at β


def test_robots_beyond_max_robots_are_fused_without_an_error_state() -> None:
    f = CooperativeFilter("qbot1", max_robots=2)
    for k, name in enumerate(["qbot1", "qbot2", "qbot3"] * 3):
        assert f.update(WorldObservation(0.1 * k, 1.0, 0.0, 1e-4, 0.0, 1e-4, name), (0.0, 0.0))
    assert f.heading_std_rad("qbot2") < math.inf
    assert f.heading_std_rad("qbot3") == math.inf and f.correction("qbot3") == OdometryCorrection()
    assert f.updates == 9


def test_a_fleet_point_round_trips_through_a_robots_odometry_frame() -> None:
    c = OdometryCorrection(0.05, -0.03, math.radians(2.0))
    about = Pose2D(1.0, 0.5, 0.3)
    x, y = c.to_odometry(2.0, 1.0, about)
    # Forward: b = o + t + R(a)(q − o).
    ca, sa = math.cos(c.dtheta_rad), math.sin(c.dtheta_rad)
    qx, qy = x - about.x_m, y - about.y_m
    assert (about.x_m + c.dx_m + ca * qx - sa * qy, about.y_m + c.dy_m + sa * qx + ca * qy) == pytest.approx((2.0, 1.0))
    assert c.pose(about) == Pose2D(1.05, 0.47, 0.3 + math.radians(2.0))


@pytest.mark.slow
@pytest.mark.parametrize("seed", [12, 20])
def test_the_ring_holds_its_spacing_over_80_s_only_with_the_odometry_errors_estimated(seed: int) -> None:
    """The demo scenario for twice the default duration: the gyro biases (σ 0.02 °/s) drift the
    classic fleet's ring off the ball (10–14° on these seeds); the joint filter keeps it ≤ 5°."""
    def run(joint: bool) -> float:
        opts = SimOptions(duration_s=80.0, seed=seed, joint=JointSettings(enabled=joint))
        return FleetSim(opts, configured_fleet_settings()).run().spacing_error_max_deg

    assert run(True) <= 5.0
    assert run(False) > 8.0


def test_the_joint_filter_is_used_up_to_joint_max_robots_and_refused_below_one() -> None:
    from qbotd.config.fleet import load_fleet_config
    from qbotd.core.errors import ConfigError
    from qbotd.fleet.knowledge import FleetKnowledge

    assert FleetKnowledge("qbot1", joint=JointSettings(max_robots=3), fleet_size=3).joint is not None
    assert FleetKnowledge("qbot1", joint=JointSettings(max_robots=3), fleet_size=4).joint is None  # classic
    assert FleetKnowledge("qbot1", joint=JointSettings(enabled=False), fleet_size=3).joint is None
    fleet = load_fleet_config(None)
    assert fleet.estimation.joint_odometry and fleet.estimation.joint_max_robots == 12
    with pytest.raises(ConfigError, match="joint_max_robots"):
        load_fleet_config(None, [("estimation.joint_max_robots", 0)])


def test_the_daemons_own_modes_get_the_estimate_in_their_odometry_frame() -> None:
    """Detection and follow steer on the raw odometry pose: the fleet-frame estimate is mapped
    back through the robot's own estimated error, so that pose sees the target where it is."""
    from qbotd.fleet.knowledge import FleetKnowledge

    joint, _, robots, _ = _fly(40.0)
    knowledge = FleetKnowledge("qbot2")
    knowledge.filter = joint
    c = knowledge.correction("qbot2")
    assert abs(c.dtheta_rad) > math.radians(1.0)
    odom = Pose2D(robots[1].odom[0], robots[1].odom[1], 0.4)
    fleet = knowledge.estimate_view(joint.t_s)
    mine = knowledge.estimate_in_odometry(joint.t_s, odom)
    assert fleet is not None and mine is not None
    ca, sa = math.cos(c.dtheta_rad), math.sin(c.dtheta_rad)
    qx, qy = mine.x_m - odom.x_m, mine.y_m - odom.y_m
    assert (odom.x_m + c.dx_m + ca * qx - sa * qy, odom.y_m + c.dy_m + sa * qx + ca * qy) == pytest.approx((fleet.x_m, fleet.y_m))
    assert (ca * mine.vx_mps - sa * mine.vy_mps, sa * mine.vx_mps + ca * mine.vy_mps) == pytest.approx((fleet.vx_mps, fleet.vy_mps))
    assert knowledge.fleet_pose(odom) == c.pose(odom)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [141, 145])
def test_long_gaps_between_sightings_coast_on_a_turn_rate_with_growing_memory(seed: int) -> None:
    """The demo scenario, 40 s: on these seeds nobody sees the ball for seconds at a time, and a
    turn rate low-passed at a fixed 3 s left the coasts 5–7 cm off (spacing 5.24° and 5.41°);
    the growing memory (``turn_rate_tau_max_s``) gives 3.2° and 4.3°."""
    r = FleetSim(SimOptions(seed=seed), configured_fleet_settings()).run()
    assert r.spacing_error_max_deg <= 5.0
    assert r.radius_error_rms_m <= 0.05 and r.target_estimate_error_rms_m <= 0.05 and r.collisions == 0
