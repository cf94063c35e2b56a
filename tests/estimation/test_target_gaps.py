"""The shared filter through the sensing pattern of a forward camera on a unicycle: detections
near the image border are refused (measured from the camera, not the robot centre), and a gap
longer than the staleness limit does not throw away the learnt motion."""

from __future__ import annotations

import math

from qbotd.core.geometry import Pose2D
from qbotd.core.observation import TargetObservation
from qbotd.estimation.target import FilterSettings, TargetFilter, WorldObservation, observation_in_world


def _seen_at(x: float, y: float) -> bool:
    obs = TargetObservation(True, 0.0, x_m=x, y_m=y, range_m=math.hypot(x, y), bearing_rad=math.atan2(y, x))
    return observation_in_world(Pose2D(0.0, 0.0, 0.0), obs) is not None


def test_border_rule_uses_the_bearing_from_the_camera() -> None:
    # (1.0, 0.42) in the robot frame: 22.8° + the disc's 6.3° from the centre fits in the 31.4°
    # half field of view, but from the camera (0.10 m ahead) the disc reaches 31.9°: cut.
    assert not _seen_at(1.0, 0.42)
    assert _seen_at(1.0, 0.30)
    assert _seen_at(1.0, -0.30) and not _seen_at(1.0, -0.42)


def _circle(t: float) -> tuple[float, float, float, float]:
    a = 0.5 * t
    return 0.6 * math.cos(a), 0.6 * math.sin(a), -0.3 * math.sin(a), 0.3 * math.cos(a)


def test_a_gap_past_the_stale_limit_keeps_the_learnt_motion() -> None:
    f = TargetFilter(FilterSettings(stale_after_s=3.0))
    for k in range(240):  # 8 s of sightings at 30 Hz
        t = k / 30.0
        x, y, _, _ = _circle(t)
        f.update(WorldObservation(t, x, y, 1e-4, 0.0, 1e-4))
    assert f.estimate(8.0 + 3.5) is None  # withdrawn while nobody sees it
    t = 8.0 + 3.5
    x, y, vx, vy = _circle(t)
    assert f.update(WorldObservation(t, x, y, 1e-4, 0.0, 1e-4))
    est = f.estimate(t)
    assert est is not None
    # Re-initialising would restart at v = 0 (0.3 m/s off); the coasted coordinated turn keeps it.
    assert math.hypot(est.vx_mps - vx, est.vy_mps - vy) < 0.08
    assert abs(f.turn_rate_radps - 0.5) < 0.1


def test_a_long_silence_still_starts_afresh() -> None:
    f = TargetFilter(FilterSettings(forget_after_s=10.0))
    for k in range(60):
        f.update(WorldObservation(k * 0.1, 0.03 * k, 0.0, 1e-4, 0.0, 1e-4))
    assert f.update(WorldObservation(30.0, 5.0, 5.0, 1e-4, 0.0, 1e-4))
    est = f.estimate(30.0)
    assert est is not None and (est.x_m, est.y_m) == (5.0, 5.0) and est.vx_mps == 0.0
