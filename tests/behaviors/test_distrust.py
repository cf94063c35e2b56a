"""Safety that does not trust the network (behaviors.distrust through FleetController): own depth
points constrain every fleet mode, a silent peer stays an obstacle whose disc grows until depth or
a message resolves it, and a robot holds (with the reason) when the constraints cannot be met
or it has heard nobody."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from qbotd.behaviors.barrier import Obstacle, SafetyParams, barrier_rows
from qbotd.behaviors.distrust import DepthPoints, DistrustSettings, DistrustState, depth_points
from qbotd.behaviors.fleet_modes import FleetController, FleetInputs, FleetSettings
from qbotd.core.views import EstimateView, PeerView
from qbotd.core.geometry import Pose2D
from qbotd.core.observation import ObstacleReport

NOW = 20.0
EST = EstimateView(NOW, 0.0, 0.0, last_update_s=NOW, started_s=0.0)  # mature, still target at the origin
POSE = Pose2D(2.0, 0.0, math.pi)  # 2 m out facing the target: the law drives it in toward the ring


def _step(
    settings: FleetSettings = FleetSettings(),
    peers: list[PeerView] | None = None,
    silent: list[PeerView] | None = None,
    depth: DepthPoints | None = None,
    last_heard_s: float | None = None,
) -> tuple[float, float, str]:
    ctrl = FleetController("encircle", settings)
    out = ctrl.step(FleetInputs("qbot1", NOW, POSE, peers or [], EST, silent or [], depth, last_heard_s))
    return out.command.linear_mps, out.command.angular_radps, out.hold


def test_free_path_drives_in() -> None:
    v, _, hold = _step()
    assert v > 0.3 and hold == ""


def test_a_silent_peer_stays_an_obstacle_and_its_disc_covering_the_robot_makes_it_hold() -> None:
    # Last heard 3 s ago at 0.8 m in front: it may be anywhere within 0.45 + 0.5·(3 − 0.5) m.
    silent = PeerView("qbot2", NOW - 3.0, 1.2, 0.0, 0.0)
    v, _, hold = _step(silent=[silent], last_heard_s=NOW - 0.05)
    assert v <= 1e-9  # does not drive toward it (backing away is allowed)
    assert "qbot2" in hold and "infeasible" in hold
    # Today's behaviour without it: the silent peer drops out and the robot drives through
    off = FleetSettings(distrust=DistrustSettings(enabled=False))
    v_off, _, hold_off = _step(off, silent=[silent], last_heard_s=NOW - 0.05)
    assert v_off > 0.3 and hold_off == ""


def test_a_stale_peer_slows_the_robot_before_it_is_even_lost() -> None:
    # 0.8 s old (within the 1 s peer timeout, beyond the 0.5 s trust age), 1.1 m ahead
    stale = PeerView("qbot2", NOW - 0.8, 0.9, 0.0, 0.0)
    fresh = replace(stale, stamp_s=NOW - 0.02)
    v_stale, _, _ = _step(peers=[stale], last_heard_s=NOW - 0.8)
    v_fresh, _, _ = _step(peers=[fresh], last_heard_s=NOW - 0.02)
    assert v_stale < 0.0 < v_fresh < 0.3  # the cooperative barrier slows it; the growing disc backs it off


def test_heard_nobody_for_the_configured_time_holds_position() -> None:
    v, w, hold = _step(last_heard_s=NOW - 2.0)
    assert abs(v) < 1e-9 and "heard no peer for 2.0 s" in hold
    assert abs(w) < 1e-6  # facing the target already: nothing to turn for
    longer = FleetSettings(distrust=DistrustSettings(hold_after_silence_s=5.0))
    v2, _, hold2 = _step(longer, last_heard_s=NOW - 2.0)
    assert v2 > 0.3 and hold2 == ""
    v3, _, hold3 = _step(last_heard_s=None)  # never heard anyone (alone, or peers not up yet)
    assert v3 > 0.3 and hold3 == ""


def test_own_depth_points_constrain_the_fleet_mode() -> None:
    ahead = DepthPoints(NOW - 0.05, ((1.6, 0.0),))  # 0.4 m ahead of the robot's centre
    v, _, _ = _step(depth=ahead)
    assert v <= 1e-6
    aside = DepthPoints(NOW - 0.05, ((2.0, 1.0),))  # well to the side: no effect
    v_aside, _, _ = _step(depth=aside)
    assert v_aside > 0.3


def test_depth_points_from_the_obstacle_report() -> None:
    report = ObstacleReport(
        1.0, nearest_m=0.8, nearest_bearing_rad=0.1, sector_bearings_rad=(0.4, 0.0, -0.4),
        sectors_free=(False, True, False), sector_range_m=1.0, sector_nearest_m=(0.6, math.inf, math.inf),
    )
    pts = depth_points(report, Pose2D(1.0, 2.0, math.pi / 2)).points
    assert pts[0] == pytest.approx((1.0 - 0.8 * math.tan(0.1), 2.8))  # x ahead → +y in the world
    assert pts[1] == pytest.approx((1.0 - 0.6 * math.sin(0.4), 2.0 + 0.6 * math.cos(0.4)))
    assert pts[2] == pytest.approx((1.0 + 1.0 * math.sin(0.4), 2.0 + 1.0 * math.cos(0.4)))  # no range: the sector's
    assert len(pts) == 3


def test_depth_re_anchors_a_silent_disc_and_a_message_resolves_it() -> None:
    state = DistrustState(DistrustSettings())
    silent = PeerView("qbot2", 10.0, 1.0, 0.0, 0.0)
    own = (3.0, 0.0)
    _, discs, _ = state.split(12.0, [], [silent], None, 0.45, own)
    assert discs[0].radius_m == pytest.approx(0.45 + 0.5 * 1.5) and discs[0].growth_mps == 0.5
    seen = DepthPoints(12.0, ((1.5, 0.3),))  # something inside the disc
    _, discs, points = state.split(12.0, [], [silent], seen, 0.45, own)
    d = discs[0]
    assert d.radius_m == pytest.approx(0.45)  # known exactly where depth saw it, growth restarts
    assert math.dist((d.x_m, d.y_m), (1.5, 0.3)) == pytest.approx(0.18)  # the body behind the surface
    assert math.dist((d.x_m, d.y_m), own) > math.dist((1.5, 0.3), own)
    assert points == []  # remembered, but farther than depth_reach_m (1.2 m) from the robot
    assert state.remember(12.0, None, (2.5, 0.0)) == [(1.5, 0.3)]
    _, discs, _ = state.split(13.0, [], [silent], None, 0.45, own)
    assert discs[0].radius_m == pytest.approx(0.45 + 0.5 * 0.5)
    heard = replace(silent, stamp_s=12.95, x_m=1.4, y_m=0.4)
    trusted, discs, _ = state.split(13.0, [heard], [], None, 0.45, own)
    assert trusted == [heard] and discs == [] and not state.anchors


def test_remembered_depth_points_expire_and_skip_points_on_heard_peers() -> None:
    state = DistrustState(DistrustSettings(depth_memory_s=1.0))
    peer = PeerView("qbot3", 5.0, 1.0, 1.0, 0.0)
    frame = DepthPoints(5.0, ((1.1, 0.9), (0.0, 0.5)))  # one on the heard peer, one unexplained
    assert state.remember(5.0, frame, (0.0, 0.0), [(1.0, 1.0)]) == [(0.0, 0.5)]
    assert state.remember(5.9, None, (0.0, 0.0)) == [(0.0, 0.5)]
    assert state.remember(6.1, None, (0.0, 0.0)) == []


def test_a_growing_disc_tightens_its_barrier_row() -> None:
    p = SafetyParams()
    still = barrier_rows((0.0, 0.0), [], [Obstacle(1.0, 0.0, clearance_m=0.5)], p)[0]
    growing = barrier_rows((0.0, 0.0), [], [Obstacle(1.0, 0.0, clearance_m=0.5, growth_mps=0.5)], p)[0]
    dist_req = 0.5 + p.point_ahead_m + p.margin_m
    assert growing[:2] == still[:2]
    assert growing[2] == pytest.approx(still[2] - 2.0 * dist_req * 0.5)
