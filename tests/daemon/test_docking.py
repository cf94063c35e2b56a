"""Docking end to end in the fake world: a dock with IR sectors, kobuki_core's algorithm in the
``docking`` mode, the robot reaching the contacts from off the centre line and charging."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from qbotd.behaviors.docking import DockingBehavior
from qbotd.behaviors.modes import ModeContext
from qbotd.daemon.control_socket import RequestError
from qbotd.core.robot import DOCK_FAR_CENTER, DOCK_FAR_LEFT, DOCK_FAR_RIGHT, DOCK_NEAR_CENTER, DockIr, DriverLimits
from qbotd.core.geometry import Pose2D
from qbotd.world.dock import DockStation

from qbotd.testing.checkout import REPO
from qbotd.testing.daemon import robot_config, start_daemon, write_scenario

DOCKED = """
    name = "dock"
    [room]
    min_x_m = -1.0
    min_y_m = -3.0
    max_x_m = 4.0
    max_y_m = 3.0
    [dock]
    x_m = 0.0
    y_m = 0.0
    theta_deg = 0.0
    [[robots]]
    name = "qbot1"
    x_m = {x}
    y_m = {y}
    theta_deg = {theta}
    [target]
    motion = {{ kind = "static", x_m = 3.5, y_m = -2.5 }}
"""


def test_the_dock_field_has_left_centre_and_right_sectors() -> None:
    dock = DockStation(0.0, 0.0, 0.0)
    assert dock.codes(2.0, 0.0) == DOCK_FAR_CENTER
    assert dock.codes(2.0, 0.8) == DOCK_FAR_LEFT  # the dock's left, seen from the dock
    assert dock.codes(2.0, -0.8) == DOCK_FAR_RIGHT
    assert dock.codes(0.4, 0.0) & DOCK_NEAR_CENTER
    assert dock.codes(-0.5, 0.0) == 0 and dock.codes(4.0, 0.0) == 0
    facing = dock.receivers(Pose2D(2.0, 0.0, math.pi))
    assert facing == DockIr(0.0, 0, DOCK_FAR_CENTER, 0)  # only the central receiver faces the dock
    away = dock.receivers(Pose2D(2.0, 0.0, 0.0))
    assert (away.right, away.central, away.left) == (0, 0, 0)


def test_the_scan_counts_the_side_then_finds_the_stream() -> None:
    """kobuki_core's transitions: left codes on the central receiver mean the robot is on the dock's
    left (dock_detector < 0); a full turn without the centre → find stream, turning CCW."""
    b = DockingBehavior(signal_window=1)
    limits = DriverLimits()

    def step(central: int = 0, right: int = 0, theta: float = 0.0) -> tuple[float, float]:
        ctx = ModeContext(0.0, limits, pose=Pose2D(0.0, 0.0, theta), extras={"dock_ir": DockIr(0.0, right, central, 0)})
        cmd = b.step(ctx).command
        return cmd.linear_mps, cmd.angular_radps

    assert step() == (0.0, 0.66) and b.state == "scan"
    assert step(central=DOCK_FAR_LEFT) == (0.0, 0.66) and b.dock_detector == -1
    for k in range(1, 14):
        step(theta=k * 0.5)
    assert b.state == "find_stream"
    assert step(theta=7.0) == (0.0, 0.33)
    assert step(right=DOCK_FAR_LEFT, theta=7.0) == (0.05, 0.0) and b.state == "get_stream"


@pytest.mark.looptime
@pytest.mark.parametrize(("x", "y", "theta"), [(1.8, 0.9, 90.0), (2.2, -0.7, 0.0)])
async def test_qbotd_dock_reaches_the_contacts_and_charges(tmp_path: Path, x: float, y: float, theta: float) -> None:
    config = robot_config(write_scenario(tmp_path, DOCKED.format(x=x, y=y, theta=theta)), ("camera.kind", "none"), ("modes.initial_mode", "stopped"))
    h = await start_daemon(config)
    try:
        await h.wait_mode("stopped", 5.0)
        assert h.daemon.request_mode("dock") == "docking"
        await h.wait_mode("docking", 1.0)
        await h.wait_for(lambda: h.daemon.mode == "stopped", 240.0, step_s=0.2)
        assert h.daemon.machine is not None and h.daemon.machine.cause == "event: docked: charging"
        pose = h.world.pose(h.name)
        assert abs(pose.y_m) < 0.06 and pose.x_m == pytest.approx(0.175, abs=0.01)
        battery = h.world.battery(h.name)
        assert battery.charging and battery.charger == "dock_charging"
        assert h.daemon.status()["dock"]["charging"] is True
        await h.wait_for(lambda: h.daemon.status()["battery"]["charging"] is True, 2.0)  # the 1 s battery poll
    finally:
        await h.stop()


@pytest.mark.looptime
async def test_without_a_dock_docking_is_refused_with_the_reason() -> None:
    h = await start_daemon(robot_config(REPO / "config" / "scenarios" / "single.toml", ("camera.kind", "none")))
    try:
        await h.wait_mode("stopped", 5.0)
        with pytest.raises(RequestError, match="cannot enter docking: no docking station"):
            h.daemon.request_mode("dock")
    finally:
        await h.stop()


@pytest.mark.looptime
async def test_auto_dock_at_low_battery_then_charging_recovers(tmp_path: Path) -> None:
    config = robot_config(write_scenario(tmp_path, DOCKED.format(x=1.5, y=0.4, theta=180.0)), ("camera.kind", "none"),
                          ("modes.initial_mode", "stopped"), ("battery.auto_dock", True))
    h = await start_daemon(config)
    try:
        await h.wait_mode("stopped", 5.0)
        h.world.set_battery(h.name, 13.2 + 10.0 * 3.3 / 95.0)  # 15 % as the Kobuki reports it
        await h.wait_mode("docking", 3.0)
        assert h.daemon.machine is not None and h.daemon.machine.cause == "battery low: 15% <= 20%: docking"
        await h.wait_for(lambda: h.daemon.mode == "stopped", 240.0, step_s=0.2)
        await h.wait_for(lambda: h.daemon.power.level == "ok", 3.0)  # charging clears the low state
        assert h.daemon.status()["power"] == {"level": "ok", "reason": ""}
    finally:
        await h.stop()
