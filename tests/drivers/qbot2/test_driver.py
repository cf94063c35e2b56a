"""QBot2Driver built from a RobotConfig through the registry, on the pty Kobuki (and fakenect)."""

from __future__ import annotations

import asyncio
import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from qbotd.codecs import kobuki as p
from qbotd.config import load_robot_config
from qbotd.core import defaults
from qbotd.core.errors import ConfigError
from qbotd.drivers.contracts import Driver
from qbotd.drivers.qbot2.driver import QBot2Driver
from qbotd.drivers.registry import create_driver
from qbotd.worldio.kobuki_pty import SimulatedKobuki

FAKENECT_LIB = Path("/usr/lib/x86_64-linux-gnu/fakenect/libfreenect.so")


def config(device: str, camera: str = "none", **extra: object):  # type: ignore[no-untyped-def]
    overrides = [("robot.driver", "qbot2"), ("qbot2.device", device), ("camera.kind", camera)]
    overrides += list(extra.items())
    return load_robot_config(defaults.packaged_dir() / "robot.toml", overrides)


async def test_registry_builds_a_working_qbot2(sim: SimulatedKobuki) -> None:
    cfg = config(sim.device, **{"start_pose.x_m": 1.5, "start_pose.y_m": -0.5, "start_pose.theta_deg": 90.0})
    driver = create_driver(cfg)
    assert isinstance(driver, QBot2Driver) and isinstance(driver, Driver)
    assert driver.camera is None and driver.name == "qbot2"
    await driver.start()
    try:
        odom = await driver.base.read_odometry()
        assert (odom.pose.x_m, odom.pose.y_m) == pytest.approx((1.5, -0.5))
        assert odom.pose.theta_rad == pytest.approx(math.pi / 2)
        assert driver.base.limits.wheel_base_m == cfg.limits.wheel_base_m
        for _ in range(40):
            await driver.base.set_velocity(0.2, 0.0)
            await asyncio.sleep(0.02)
        odom = await driver.base.read_odometry()
        assert odom.pose.y_m > -0.5 + 0.05  # heading 90°: forward is +y in odom
        assert abs(odom.pose.x_m - 1.5) < 0.01
    finally:
        await driver.close()
        await driver.close()
    for _ in range(100):
        if sim.last_base_control() == p.BaseControl(0, 0):
            break
        await asyncio.sleep(0.01)
    assert sim.last_base_control() == p.BaseControl(0, 0)


def test_fake_camera_is_refused_with_a_clear_message() -> None:
    with pytest.raises(ConfigError, match="--camera none"):
        QBot2Driver(config("/dev/null", camera="fake"))


@pytest.mark.slow
@pytest.mark.skipif(not FAKENECT_LIB.exists(), reason="fakenect missing: apt-get install libfreenect-dev libusb-1.0-0-dev")
def test_whole_driver_with_kinect_on_fakenect(sim: SimulatedKobuki, tmp_path: Path) -> None:
    import numpy as np

    from qbotd.worldio.fakenect import write_recording

    rgb = np.full((480, 640, 3), 90, np.uint8)
    depth = np.full((480, 640), 1500, np.uint16)
    write_recording(tmp_path, [(rgb, depth)] * 30)
    code = textwrap.dedent(
        f"""
        import asyncio, json, os
        from qbotd.config import load_robot_config
        from qbotd.core import defaults
        from qbotd.drivers.registry import create_driver

        async def main():
            cfg = load_robot_config(defaults.packaged_dir() / "robot.toml", [("robot.driver", "qbot2"),
                ("qbot2.device", {sim.device!r}), ("camera.kind", "kinect")])
            driver = create_driver(cfg)
            await driver.start()
            frame = await driver.camera.read_frame()
            for _ in range(25):
                await driver.base.set_velocity(0.2, 0.0)
                await asyncio.sleep(0.02)
            odom = await driver.base.read_odometry()
            print("RESULT " + json.dumps({{"depth": int(frame.depth_mm[240, 320]), "rgb": frame.rgb[0, 0].tolist(),
                   "x_m": odom.pose.x_m, "firmware": driver.base.info()["firmware_version"]}}), flush=True)
            await driver.base.stop()
            os._exit(0)

        asyncio.run(main())
        """
    )
    env = {**os.environ, "LD_PRELOAD": str(FAKENECT_LIB), "FAKENECT_PATH": str(tmp_path)}
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    lines = [line for line in proc.stdout.splitlines() if line.startswith("RESULT ")]
    if not lines and "No module named 'freenect'" in proc.stderr + proc.stdout:
        pytest.skip("python binding 'freenect' not installed: pip install 'qbotd[kinect]'")
    assert lines, proc.stdout[-2000:] + proc.stderr[-2000:]
    result = json.loads(lines[-1][7:])
    assert abs(result["depth"] - 1500) <= 20
    assert result["rgb"] == [90, 90, 90]
    assert result["x_m"] > 0.03
    assert result["firmware"] == "1.2.0"


async def test_the_qbot2_driver_passes_the_conformance_check(sim: SimulatedKobuki) -> None:
    """The shipped conformance check on the QBot2 driver, against the pty Kobuki (no camera)."""
    from qbotd.testing.conformance import check_driver

    report = await check_driver(create_driver(config(sim.device)))
    assert report.driver == "qbot2" and not report.camera
    assert "base.read_battery(): finite voltage, percent in [0, 100]" in report.checks
