"""The fleet component hands the daemon's own modes the shared estimate on the loop clock: every
stamp in it moves by the same offset, so ages computed from it are the fleet clock's ages."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from qbotd.config.fleet import FleetConfig, load_fleet_config
from qbotd.core.geometry import Pose2D
from qbotd.core.observation import ObstacleReport, Perception, TargetObservation
from qbotd.core.robot import Odometry, SafetyState
from qbotd.daemon.extension import DaemonSnapshot
from qbotd.estimation.target import WorldObservation
from qbotd.fleet.component import FleetComponent
from qbotd.fleet.knowledge import FleetKnowledge
from qbotd.sim.daemons import run_daemons
from qbotd.sim.fleet import SimOptions
from qbotd.testing.checkout import REPO


async def test_estimate_for_the_daemon_is_restamped_consistently(tmp_path: Path) -> None:
    comp = FleetComponent(FleetConfig(), tmp_path)
    fleet_now = 1000.0
    comp._clock = lambda: fleet_now  # a fleet (driver) clock far from the loop's
    comp.knowledge = FleetKnowledge("qbot1")
    for k in range(20):
        comp.knowledge.fuse(WorldObservation(990.0 + 0.5 * k, 0.1 * k, 0.0, 1e-4, 0.0, 1e-4, "qbot1"), (0.0, 0.0))
    fleet_view = comp.knowledge.estimate_view(fleet_now)
    view = comp._estimate_for_daemon()
    assert fleet_view is not None and view is not None
    offset = asyncio.get_running_loop().time() - fleet_now
    assert view.stamp_s == pytest.approx(fleet_view.stamp_s + offset)
    assert view.last_update_s == pytest.approx(fleet_view.last_update_s + offset)
    assert view.started_s == pytest.approx(fleet_view.started_s + offset)


async def test_without_a_driver_clock_the_fleet_clock_is_the_wall_clock_and_own_sightings_are_restamped(tmp_path: Path) -> None:
    """The QBot2 stamps frames and odometry on the loop's monotonic clock, which means nothing on
    another robot: the fleet shares the (chrony-disciplined) wall clock, and this robot's own
    sighting goes into the shared filter — and out to its peers — at the wall-clock instant of its
    frame, not at its monotonic stamp."""
    comp = FleetComponent(FleetConfig(), tmp_path)
    comp.knowledge = FleetKnowledge("qbot1")
    loop_now = asyncio.get_running_loop().time()
    assert comp.now() == pytest.approx(time.time(), abs=0.05)
    frame_s = loop_now - 0.05  # the frame was taken 50 ms ago
    odom = Odometry(frame_s, Pose2D(0.0, 0.0, 0.0), 0.0, 0.0, "world")
    target = TargetObservation(True, frame_s, range_m=1.0, x_m=1.0, y_m=0.0, bearing_rad=0.0, confidence=0.9)
    perception = Perception(target, ObstacleReport(frame_s))
    snapshot = DaemonSnapshot("qbot1", "encircle", True, odom, perception, SafetyState())
    comp.host = SimpleNamespace(snapshot=lambda: snapshot, robot_id="qbot1")  # type: ignore[assignment]
    comp._on_tick(loop_now)
    report = comp.knowledge.own_report
    assert report is not None and (report.x_m, report.y_m) == pytest.approx((1.0, 0.0))
    assert report.stamp_s == pytest.approx(time.time() - 0.05, abs=0.05)
    # Fused when published, as the peers get it: every filter in the fleet takes the same sightings.
    assert comp.knowledge.fused_own == 0
    assert comp._local_state() is not None and comp.knowledge.fused_own == 1


# A safety fault is not lifted by the fleet: after a wheel drop the robot stays in fault until an
# operator acts, even when the shared estimate is fresh and the sensor has cleared.
pytestmark = pytest.mark.slow


def test_wheel_drop_fault_is_not_resumed_into_encircle(tmp_path: Path) -> None:
    scenario = tmp_path / "drop.toml"
    scenario.write_text(
        (REPO / "config" / "scenarios" / "demo-static.toml").read_text()
        + '\n[[events]]\nt_s = 8.0\nrobot = "qbot1"\nkind = "wheel_drop"\nside = "left"\nduration_s = 0.5\n'
    )
    opts = SimOptions(behavior="encircle", robots=3, duration_s=14.0, settle_s=10.0, scenario=str(scenario))
    result = run_daemons(opts, load_fleet_config())
    assert result.modes["qbot1"] == "fault"
    assert result.modes["qbot2"] == result.modes["qbot3"] == "encircle"
