"""The fake driver: satisfies the contracts, moves on the event loop's clock, stops when it must."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

import numpy as np
import pytest

from qbotd.config import RobotConfig, load_robot_config
from qbotd.core.errors import ConfigError
from qbotd.core.robot import DriverLimits, SafetyState
from qbotd.drivers.contracts import Base, Camera, Driver
from qbotd.drivers.fake.driver import FakeBase, FakeDriver
from qbotd.drivers.fake.link import LocalLink, LoopClock
from qbotd.drivers.registry import create_driver
from qbotd.testing.checkout import REPO
from qbotd.world.scenario import load_scenario
from qbotd.world.world import RobotSnapshot, World


def _config(**fake: object) -> RobotConfig:
    overrides = [(f"fake.{k}", v) for k, v in fake.items()]
    return load_robot_config(REPO / "config" / "robot.toml", overrides)


def test_registry_builds_a_fake_driver_that_satisfies_the_protocols() -> None:
    driver = create_driver(_config())
    assert isinstance(driver, FakeDriver)
    assert isinstance(driver, Driver)
    assert isinstance(driver.base, Base)
    assert isinstance(driver.camera, Camera)
    assert driver.name == "qbot1"
    assert driver.base.limits.max_wheel_speed_mps == 0.7


def test_unknown_robot_name_is_a_clear_config_error() -> None:
    with pytest.raises(ConfigError, match=r"robot 'qbot9' is not in the scenario \(robots: qbot1, qbot2, qbot3\)"):
        FakeDriver(_config(name="qbot9"))


def test_bad_scenario_is_a_config_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[room]\nmin_x_m = 'x'\n")
    with pytest.raises(ConfigError, match="bad.toml: room.min_x_m"):
        FakeDriver(_config(scenario=str(bad)))


@pytest.mark.looptime
async def test_drives_on_loop_time_and_stops_by_watchdog() -> None:
    driver = FakeDriver(_config(scenario="single"))
    await driver.start()
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    start = (await driver.base.read_odometry()).pose
    for _ in range(200):  # 10 s of loop time at 20 Hz
        await driver.base.set_velocity(0.2, 0.0)
        await asyncio.sleep(0.05)
    assert loop.time() - t0 == pytest.approx(10.0, abs=0.05)
    odom = await driver.base.read_odometry()
    assert odom.stamp_s == pytest.approx(driver.clock(), abs=0.01)
    assert odom.pose.x_m - start.x_m == pytest.approx(0.2 * 10.0 - 0.2 * 0.2 / (2 * 0.5), abs=0.02)  # minus the ramp
    assert odom.linear_mps == pytest.approx(0.2)
    await asyncio.sleep(1.0)  # commands stop: the world's watchdog stops the wheels
    assert (await driver.base.read_odometry()).linear_mps == 0.0
    assert driver.world is not None and driver.world.counters["watchdog"] == 1
    battery = await driver.base.read_battery()
    assert 13.2 < battery.voltage_v < 16.4 and 0 < battery.percent <= 100
    await driver.close()


@pytest.mark.looptime
async def test_safety_listener_fires_on_bump_and_release() -> None:
    driver = FakeDriver(_config(scenario="single"))
    seen: list[SafetyState] = []
    driver.base.add_safety_listener(seen.append)
    await driver.start()
    # qbot1 starts at (0.5, 0) facing +x; the east wall is at 3.0.
    for _ in range(150):
        await driver.base.set_velocity(0.5, 0.0)
        await asyncio.sleep(0.05)
        if seen:
            break
    assert seen and seen[0].bumper_center and not seen[0].bumper_left
    assert driver.world is not None
    assert driver.world.pose("qbot1").x_m == pytest.approx(3.0 - 0.175, abs=1e-6)
    await driver.base.stop()
    for _ in range(20):
        await driver.base.set_velocity(-0.2, 0.0)
        await asyncio.sleep(0.05)
    assert len(seen) == 2 and not seen[1].triggered
    await driver.close()


@pytest.mark.looptime
async def test_a_failing_safety_listener_neither_stops_the_feedback_loop_nor_the_others() -> None:
    driver = FakeDriver(_config(scenario="single"))
    seen: list[SafetyState] = []

    def broken(_: SafetyState) -> None:
        raise RuntimeError("listener bug")

    driver.base.add_safety_listener(broken)
    driver.base.add_safety_listener(seen.append)
    await driver.start()
    for _ in range(150):  # into the east wall, then back off it: two safety changes
        await driver.base.set_velocity(0.5, 0.0)
        await asyncio.sleep(0.05)
        if seen:
            break
    await driver.base.stop()
    for _ in range(20):
        await driver.base.set_velocity(-0.2, 0.0)
        await asyncio.sleep(0.05)
    assert [s.triggered for s in seen] == [True, False]  # the poll loop survived the first failure
    assert driver.base.listener_errors == 2
    await driver.close()


class _BuggySnapshots(LocalLink):
    """An in-process world link whose snapshot has a bug for the next ``failures`` calls."""

    failures = 0

    async def snapshot(self, robot: str) -> RobotSnapshot:
        if self.failures:
            self.failures -= 1
            raise KeyError("a bug in the feedback path")
        return await super().snapshot(robot)


@pytest.mark.looptime
async def test_unexpected_poll_errors_hold_the_wheels_until_a_poll_succeeds_and_the_poll_goes_on() -> None:
    limits = DriverLimits()
    world = World(load_scenario("single", robot_radius_m=limits.robot_radius_m), limits)
    link = _BuggySnapshots(world, LoopClock())
    base = FakeBase("qbot1", limits, link)
    seen: list[SafetyState] = []
    base.add_safety_listener(seen.append)
    poller = asyncio.get_running_loop().create_task(base.poll())

    async def drive(seconds: float) -> None:  # commands at 20 Hz, inside the base's watchdog
        for _ in range(round(seconds / 0.05)):
            await base.set_velocity(0.3, 0.0)
            await asyncio.sleep(0.05)

    await drive(1.0)
    assert world.odometry("qbot1").linear_mps == pytest.approx(0.3, abs=0.02)
    link.failures = 30  # 0.6 s of failing polls while the daemon keeps commanding
    await drive(0.5)
    assert 20 <= base.poll_errors < 30
    assert abs(world.odometry("qbot1").linear_mps) < 0.01  # blind to its bumpers: held still
    await drive(1.0)
    assert world.odometry("qbot1").linear_mps == pytest.approx(0.3, abs=0.02)  # feed back: drives
    for _ in range(200):  # then into the east wall: the poll still reports safety changes
        await base.set_velocity(0.5, 0.0)
        await asyncio.sleep(0.05)
        if seen:
            break
    assert seen and seen[0].triggered
    assert not poller.done()
    poller.cancel()
    with pytest.raises(asyncio.CancelledError):
        await poller


@pytest.mark.looptime
async def test_close_is_idempotent_and_stops_wheels() -> None:
    driver = FakeDriver(_config(scenario="single"))
    await driver.start()
    await driver.base.set_velocity(0.3, 0.5)
    await asyncio.sleep(0.1)
    await driver.close()
    await driver.close()
    assert driver.world is not None
    snap = driver.world.snapshot("qbot1")
    assert (snap.command_left_mps, snap.command_right_mps, snap.wheel_left_mps, snap.wheel_right_mps) == (0.0, 0.0, 0.0, 0.0)
    await driver.base.set_velocity(0.3, 0.0)  # ignored once closed
    assert driver.world.snapshot("qbot1").command_left_mps == 0.0


@pytest.mark.looptime
async def test_non_finite_command_stops_first_then_raises() -> None:
    driver = FakeDriver(_config(scenario="single"))
    await driver.start()
    await driver.base.set_velocity(0.3, 0.0)
    await asyncio.sleep(0.1)
    with pytest.raises(ValueError, match="non-finite"):
        await driver.base.set_wheel_speeds(math.nan, 0.1)
    assert driver.world is not None and driver.world.snapshot("qbot1").wheel_left_mps == 0.0
    await driver.close()


@pytest.mark.looptime
async def test_drivers_sharing_one_world_see_each_other() -> None:
    world = World.from_file("demo")
    clock = LoopClock()
    drivers = [FakeDriver.in_world(_config(name=name), world, clock) for name in ("qbot1", "qbot2")]
    for d in drivers:
        await d.start()
    for _ in range(40):
        await drivers[1].base.set_velocity(0.3, 0.0)
        await asyncio.sleep(0.05)
    pose2 = world.pose("qbot2")
    assert pose2.x_m < 1.5 - 0.4  # qbot2 faced -x and drove
    scene = world.scene("qbot1")
    cyl = {c.name: c for c in scene.cylinders}
    assert set(cyl) == {"qbot2", "qbot3"}
    assert (cyl["qbot2"].x_m, cyl["qbot2"].y_m) == (pose2.x_m, pose2.y_m)
    assert drivers[0].clock() == drivers[1].clock()
    for d in drivers:
        await d.close()


def _yellow(rgb: np.ndarray) -> np.ndarray:
    """The vision's default RGB range for the yellow ball."""
    return (rgb[..., 0] >= 150) & (rgb[..., 1] >= 120) & (rgb[..., 2] <= 90)


@pytest.mark.looptime
async def test_camera_frames_arrive_on_ticks_and_show_the_ball() -> None:
    driver = FakeDriver(_config(scenario="demo"))
    assert driver.camera is not None and driver.world is not None
    await driver.start()
    frames = [await driver.camera.read_frame() for _ in range(3)]
    stamps = [f.stamp_s for f in frames]
    assert [f.seq for f in frames] == [1, 2, 3]
    assert all(b - a == pytest.approx(1 / 30, abs=0.006) for a, b in zip(stamps, stamps[1:]))
    frame = frames[-1]
    assert frame.rgb.shape == (480, 640, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth_mm.shape == (480, 640) and frame.depth_mm.dtype == np.uint16
    assert frame.intrinsics == driver.camera.intrinsics
    # qbot1 at (-1.5, 0) looks along +x; the ball is on its 0.6 m circle around the origin.
    ball = driver.world.target_path.state(frame.stamp_s)
    mask = _yellow(frame.rgb)
    assert mask.sum() > 100
    u = float(np.nonzero(mask)[1].mean())
    expected_u = 319.5 - 525.0 * (ball.y_m - 0.0) / (ball.x_m - (-1.5) - 0.10)
    assert u == pytest.approx(expected_u, abs=3.0)
    depth = frame.depth_mm[mask & (frame.depth_mm > 0)]
    near_m = ball.x_m + 1.5 - 0.10 - 0.12
    assert float(np.median(depth)) / 1000 == pytest.approx(near_m + 0.04, abs=0.06)
    await driver.close()


@pytest.mark.looptime
async def test_camera_none_means_no_camera() -> None:
    config = load_robot_config(REPO / "config" / "robot.toml", [("camera.kind", "none")])
    driver = FakeDriver(config)
    assert driver.camera is None
    await driver.start()
    await driver.close()


async def test_the_fake_driver_passes_the_conformance_check() -> None:
    """The shipped check third-party authors run, on the fake driver with its synthetic Kinect."""
    from qbotd.testing.conformance import check_driver

    config = load_robot_config(REPO / "config" / "robot.toml", [("fake.scenario", "single")])
    report = await check_driver(FakeDriver(config))
    assert report.driver == "qbot1" and report.camera
    assert "camera.read_frame(): registered RGB-D of the advertised size, a new frame each time" in report.checks


async def test_the_conformance_check_catches_a_camera_that_repeats_frames() -> None:
    from qbotd.testing.conformance import ConformanceError, check_driver

    config = load_robot_config(REPO / "config" / "robot.toml", [("fake.scenario", "single")])
    driver = FakeDriver(config)
    assert driver.camera is not None
    driver.camera.inject_fault("repeat")  # type: ignore[attr-defined]
    with pytest.raises(ConformanceError, match="a frame already returned"):
        await check_driver(driver)
