"""Review finding: one peer observation stamped far ahead of the fleet clock re-initialised the
shared filter there, after which every real observation was "too late" and ignored."""

from __future__ import annotations

from qbotd.fleet.knowledge import FleetKnowledge
from qbotd.mesh.schema import VERSION, State, TargetReport


def _state(robot_id: str, seq: int, stamp_s: float, target: TargetReport | None = None) -> State:
    return State(VERSION, robot_id, 7, seq, stamp_s, "world", 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, "encircle", target)


def test_a_target_stamped_far_in_the_future_does_not_take_over_the_estimate() -> None:
    k = FleetKnowledge("qbot1")
    for i in range(20):  # an honest peer sees the target at (2, 0)
        t = 1.0 + 0.05 * i
        k.on_state(_state("qbot2", i + 1, t, TargetReport(t, 2.0, 0.0, 1e-3, 0.0, 1e-3)), t + 0.01)
    before = k.fused_peer
    k.on_state(_state("qbot3", 1, 2.0, TargetReport(1.0e9, 50.0, 50.0, 1e-3, 0.0, 1e-3)), 2.0)
    for i in range(20):  # and keeps seeing it
        t = 2.0 + 0.05 * i
        k.on_state(_state("qbot2", 100 + i, t, TargetReport(t, 2.0, 0.0, 1e-3, 0.0, 1e-3)), t + 0.01)
    est = k.estimate(3.0)
    assert est is not None
    assert abs(est.x_m - 2.0) < 0.05 and abs(est.y_m) < 0.05
    assert k.fused_peer == before + 20
    assert k.ignored_future == 1
