"""The shared target filter: accuracy on a moving target, late measurements, gating, staleness."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qbotd.core.geometry import Pose2D
from qbotd.core.observation import TargetObservation
from qbotd.estimation.target import FilterSettings, TargetFilter, WorldObservation, observation_in_world
from qbotd.fleet.knowledge import FleetKnowledge
from qbotd.mesh.schema import VERSION, State, TargetReport


def _circle(t: float) -> tuple[float, float]:
    return 0.6 * math.cos(0.5 * t), 0.6 * math.sin(0.5 * t)


def test_observation_in_world_rotates_and_covaries() -> None:
    pose = Pose2D(1.0, 2.0, math.pi / 2)
    obs = TargetObservation(True, 0.0, x_m=2.0, y_m=0.0, range_m=2.0, bearing_rad=0.0)
    w = observation_in_world(pose, obs)
    assert w is not None
    assert (w.x_m, w.y_m) == pytest.approx((1.0, 4.0))
    assert w.var_yy_m2 > w.var_xx_m2  # range noise lies along world y here
    assert observation_in_world(pose, TargetObservation.missing(0.0, "none")) is None


def _run(delays: list[float], seed: int = 0) -> float:
    rng = np.random.default_rng(seed)
    f = TargetFilter()
    errs = []
    pending: list[tuple[float, WorldObservation]] = []
    for k in range(600):
        t = k / 30.0
        x, y = _circle(t)
        for src, delay in enumerate(delays):
            nx, ny = rng.normal(0, 0.02, 2)
            pending.append((t + delay, WorldObservation(t, x + nx, y + ny, 4e-4, 0.0, 4e-4, str(src))))
        for arrival, obs in sorted(pending, key=lambda p: p[0]):
            if arrival <= t:
                f.update(obs)
        pending = [p for p in pending if p[0] > t]
        est = f.estimate(t)
        if est is not None and t > 3.0:
            tx, ty = _circle(t)
            errs.append((est.x_m - tx) ** 2 + (est.y_m - ty) ** 2)
    return math.sqrt(sum(errs) / len(errs))


def test_tracks_a_circling_target_better_than_one_sensor() -> None:
    single = _run([0.0])
    fused = _run([0.0, 0.05, 0.12])
    assert single < 0.03
    assert fused < single


def test_late_measurements_are_compensated_not_ignored() -> None:
    f = TargetFilter()
    for k in range(30):  # a target moving at 0.3 m/s along x
        f.update(WorldObservation(k * 0.1, 0.3 * k * 0.1, 0.0, 1e-4, 0.0, 1e-4))
    before = f.estimate(2.9)
    assert before is not None
    late = WorldObservation(2.6, 0.3 * 2.6, 0.0, 1e-4, 0.0, 1e-4)  # consistent, 0.3 s late
    assert f.update(late)
    after = f.estimate(2.9)
    assert after is not None and abs(after.x_m - 0.87) < 0.01


def test_gate_rejects_outlier_then_recovers_after_a_jump() -> None:
    f = TargetFilter(FilterSettings(reset_after=5))
    for k in range(20):
        f.update(WorldObservation(k * 0.1, 0.0, 0.0, 1e-4, 0.0, 1e-4))
    assert not f.update(WorldObservation(2.0, 5.0, 5.0, 1e-4, 0.0, 1e-4))
    est = f.estimate(2.0)
    assert est is not None and math.hypot(est.x_m, est.y_m) < 0.01
    for k in range(5):  # the target really is elsewhere now
        f.update(WorldObservation(2.1 + k * 0.1, 3.0, 3.0, 1e-4, 0.0, 1e-4))
    est = f.estimate(2.6)
    assert est is not None and math.hypot(est.x_m - 3.0, est.y_m - 3.0) < 0.05


def test_stale_estimate_is_withdrawn() -> None:
    f = TargetFilter(FilterSettings(stale_after_s=1.0))
    f.update(WorldObservation(0.0, 1.0, 1.0, 1e-4, 0.0, 1e-4))
    assert f.estimate(0.9) is not None
    assert f.estimate(1.1) is None


def test_knowledge_fuses_each_peer_observation_once() -> None:
    k = FleetKnowledge("qbot1")
    report = TargetReport(1.0, 0.5, 0.5, 1e-3, 0.0, 1e-3)
    for seq in range(1, 5):  # the peer republishes the same observation at 20 Hz
        state = State(VERSION, "qbot2", 1, seq, 1.0 + seq * 0.05, "world", 1, 1, 0, 0, 0, 0.08, "encircle", report)
        k.on_state(state, 1.0 + seq * 0.05)
    assert k.fused_peer == 1
    assert [p.robot_id for p in k.peer_views(1.3)] == ["qbot2"]
    assert k.peer_views(3.0) == []  # silent for longer than the timeout


def test_turn_rate_is_not_learnt_from_a_velocity_that_is_still_noise() -> None:
    """Right after a start the velocity is mostly its prior's noise: its heading changes are no
    turn rate (an early wrong turn rate bent the coast off a straight-moving target)."""

    def early_turn_rate(snr: float) -> float:
        rng = np.random.default_rng(4)
        f = TargetFilter(FilterSettings(turn_min_speed_snr=snr))
        for k in range(6):  # 0.2 s of a target moving straight at 0.3 m/s, 1 cm noise
            t = k / 30
            f.update(WorldObservation(t, 0.3 * t + rng.normal(0, 0.01), rng.normal(0, 0.01), 2.5e-4, 0.0, 2.5e-4))
        return f.turn_rate_radps

    assert early_turn_rate(3.0) == 0.0  # speed 0.26 m/s against a σ of 0.11 m/s: not learnt
    assert abs(early_turn_rate(0.0)) > 0.03


def test_filter_reports_since_when_it_tracks() -> None:
    f = TargetFilter(FilterSettings(forget_after_s=2.0))
    for k in range(30):
        f.update(WorldObservation(1.0 + k * 0.1, 0.0, 0.0, 1e-4, 0.0, 1e-4))
    est = f.estimate(4.0)
    assert est is not None and est.started_s == 1.0
    f.update(WorldObservation(7.0, 0.0, 0.0, 1e-4, 0.0, 1e-4))  # after a silence beyond forget_after_s
    est = f.estimate(7.0)
    assert est is not None and est.started_s == 7.0
