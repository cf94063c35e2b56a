"""Calibration routines against the fake driver, whose world has known true values that differ
from what the config assumes: each routine must recover the truth, and refuse when its premise
(standing still, a clear spin, floor in view) does not hold."""

from __future__ import annotations

import asyncio
import json
import math
import subprocess
import sys
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import pytest

from qbotd.cli.calibrate import Measured, measure_camera, measure_gyro_bias, measure_wheel_base
from qbotd.config.robot import load_robot_config, override_path
from qbotd.drivers.fake.driver import FakeDriver
from qbotd.estimation.calibration import CalibrationRefused

from qbotd.testing.checkout import REPO
from qbotd.testing.daemon import robot_config, write_scenario

TRUTH = """
    name = "calibration"
    [room]
    min_x_m = -4.0
    min_y_m = -4.0
    max_x_m = 4.0
    max_y_m = 4.0
    [noise]
    odom_noise_std = 0.002
    gyro_weight = 0.98       # heading blended as the QBot2 driver does
    [[robots]]
    name = "qbot1"
    truth = {{ wheel_base_m = {b}, gyro_bias_dps = {bias}, camera_height_m = {h}, camera_tilt_deg = {tilt} }}
    [target]
    motion = {{ kind = "static", x_m = 3.0, y_m = 3.0 }}
"""


def scenario(tmp: Path, b: float = 0.2281, bias: float = 0.73, h: float = 0.335, tilt: float = 6.5) -> Path:
    return write_scenario(tmp, TRUTH.format(b=b, bias=bias, h=h, tilt=tilt))


async def on_fake(tmp: Path, routine: Callable[..., Awaitable[Measured]], *args: Any, overrides: tuple[tuple[str, Any], ...] = ()) -> Measured:
    """Run a calibration routine on a fake robot of the truth scenario."""
    config = robot_config(scenario(tmp), *overrides, small=False)
    driver = FakeDriver(config)
    await driver.start()
    try:
        return await routine(driver, config, *args)
    finally:
        await driver.close()


@pytest.mark.looptime
async def test_gyro_bias_is_recovered_and_then_used_by_odometry(tmp_path: Path) -> None:
    m = await on_fake(tmp_path, measure_gyro_bias, 5.0)
    old, new = m.values["calibration.gyro_bias_dps"]
    assert old == 0.0 and new == pytest.approx(0.73, abs=0.01)

    async def heading_drift(bias_dps: float) -> float:
        drv = FakeDriver(robot_config(scenario(tmp_path), ("calibration.gyro_bias_dps", bias_dps), small=False))
        await drv.start()
        try:
            t0 = (await drv.base.read_odometry()).pose.theta_rad
            await asyncio.sleep(60.0)
            return math.degrees((await drv.base.read_odometry()).pose.theta_rad - t0)
        finally:
            await drv.close()

    assert abs(await heading_drift(0.0)) > 40.0  # 0.73 deg/s for a minute, blended at 0.98
    assert abs(await heading_drift(new)) < 1.0


@pytest.mark.looptime
async def test_a_robot_that_moves_is_refused(tmp_path: Path) -> None:
    config = robot_config(scenario(tmp_path), small=False)
    driver = FakeDriver(config)
    await driver.start()

    async def push() -> None:
        await asyncio.sleep(1.0)
        for _ in range(10):
            await driver.base.set_velocity(0.05, 0.0)
            await asyncio.sleep(0.05)

    try:
        pusher = asyncio.create_task(push())
        with pytest.raises(CalibrationRefused, match="the robot moved: the wheels turned"):
            await measure_gyro_bias(driver, config, 3.0)
        await pusher
    finally:
        await driver.close()


@pytest.mark.looptime
async def test_wheel_base_is_recovered_by_spinning(tmp_path: Path) -> None:
    m = await on_fake(tmp_path, measure_wheel_base, 3.0, 1.5, overrides=(("calibration.gyro_bias_dps", 0.73),))
    old, new = m.values["limits.wheel_base_m"]
    assert old == 0.235 and new == pytest.approx(0.2281, abs=0.0005)
    assert m.detail["gyro_turn_deg"] == pytest.approx(1080.0, abs=15.0)


@pytest.mark.looptime
async def test_camera_height_and_tilt_are_recovered_from_the_floor(tmp_path: Path) -> None:
    m = await on_fake(tmp_path, measure_camera, 3)
    assert m.values["camera.height_m"][0] == 0.30 and m.values["camera.height_m"][1] == pytest.approx(0.335, abs=0.005)
    assert m.values["camera.tilt_deg"][0] == 0.0 and m.values["camera.tilt_deg"][1] == pytest.approx(6.5, abs=0.3)


def test_the_command_shows_old_and_new_and_writes_only_with_write(tmp_path: Path) -> None:
    cfg = tmp_path / "robot.toml"
    cfg.write_text(f'[fake]\nscenario = "{scenario(tmp_path)}"\n')
    run = lambda *a: subprocess.run([sys.executable, "-m", "qbotd", "calibrate", "gyro", "--duration", "1.5", "--config", str(cfg), *a],  # noqa: E731
                                    capture_output=True, text=True, cwd=REPO, timeout=60)
    shown = run()
    assert shown.returncode == 0, shown.stderr
    assert shown.stdout.startswith("calibration.gyro_bias_dps: configured 0, measured 0.7")
    assert "not saved" in shown.stdout and not override_path(cfg).exists()
    saved = run("--write", "--json")
    assert saved.returncode == 0, saved.stderr
    report = json.loads(saved.stdout)
    assert report["written"] == str(override_path(cfg))
    assert load_robot_config(cfg).calibration.gyro_bias_dps == pytest.approx(0.73, abs=0.02)


async def test_gyro_bias_and_wheel_base_on_the_pty_kobuki() -> None:
    """The hardware path: KobukiBase over a real pty to the simulated Kobuki, whose gyro drifts
    0.5 °/s and whose motors turn on the firmware's 0.230 m track (the config says 0.235)."""
    from qbotd.drivers.qbot2.driver import QBot2Driver
    from qbotd.worldio.kobuki_pty import SimKobukiSettings, SimulatedKobuki

    sim = SimulatedKobuki(SimKobukiSettings(gyro_bias_dps=0.5))
    sim.start()
    try:
        config = load_robot_config(None, [("robot.driver", "qbot2"), ("camera.kind", "none"), ("qbot2.device", sim.device)])
        driver = QBot2Driver(config)
        await driver.start()
        try:
            gyro = await measure_gyro_bias(driver, config, 2.0)
            assert gyro.values["calibration.gyro_bias_dps"][1] == pytest.approx(0.5, abs=0.02)
            calibrated = load_robot_config(None, [("calibration.gyro_bias_dps", gyro.values["calibration.gyro_bias_dps"][1])])
            spin = await measure_wheel_base(driver, calibrated, 1.0, 2.0)
        finally:
            await driver.close()
    finally:
        sim.stop()
    assert spin.values["limits.wheel_base_m"] == (0.235, pytest.approx(0.230, abs=0.001))
