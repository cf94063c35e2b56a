"""Stale or invalid camera data never looks fresh (fake world, looptime, real OpenCV vision).

Before: a camera repeating one frame (same ``seq`` and ``stamp_s``) at 30 Hz counted as fresh, and
the robot drove blind; a camera delivering only invalid frames was never a fault, and passed the
start-up check.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from qbotd.testing.daemon import robot_config, start_daemon, write_scenario

AHEAD = """
    name = "ahead"
    [room]
    min_x_m = -3.0
    min_y_m = -3.0
    max_x_m = 6.0
    max_y_m = 3.0
    [[robots]]
    name = "qbot1"
    x_m = 0.0
    y_m = 0.0
    theta_deg = 0.0
    [target]
    color = [235, 205, 30]
    motion = { kind = "static", x_m = 4.0, y_m = 0.0 }
"""


def camera(h: Any) -> Any:
    return h.driver.camera


async def _following(tmp_path: Path) -> Any:
    h = await start_daemon(robot_config(write_scenario(tmp_path, AHEAD)))
    await h.wait_mode("follow", 15)
    await h.wait_for(lambda: h.daemon.last_command.linear_mps > 0.2, 10)
    return h


@pytest.mark.looptime
@pytest.mark.parametrize(("fault", "cause"), [("repeat", "repeated frames"), ("invalid", "invalid frames in a row")])
async def test_a_camera_that_repeats_or_only_sends_invalid_frames_is_a_fault(tmp_path: Path, fault: str, cause: str) -> None:
    h = await _following(tmp_path)
    camera(h).inject_fault(fault)
    await h.wait_mode("fault", 3)
    assert h.daemon.machine is not None and cause in h.daemon.machine.fault_reason
    await h.wait_for(lambda: h.wheel_speeds() == pytest.approx((0.0, 0.0), abs=1e-3), 2)
    status = h.daemon.status()
    assert status["camera"]["stalled"]
    if fault == "repeat":
        assert status["camera"]["repeated_frames"] > 0
    else:
        assert status["camera"]["invalid_streak"] >= h.daemon.config.camera.max_invalid_frames
    camera(h).inject_fault("")
    await h.wait_for(lambda: h.daemon.mode in ("detection", "follow"), 5)
    await h.stop()


@pytest.mark.looptime
@pytest.mark.parametrize(("fault", "reason"), [("invalid", "no valid frame"), ("repeat", "frame rate")])
async def test_startup_fails_with_a_camera_that_delivers_nothing_usable(tmp_path: Path, fault: str, reason: str) -> None:
    h = await start_daemon(robot_config(write_scenario(tmp_path, AHEAD)))
    camera(h).inject_fault(fault)
    await h.wait_mode("fault", 15)
    assert h.daemon.machine is not None and h.daemon.machine.fault_reason.startswith("startup: camera")
    assert reason in h.daemon.machine.fault_reason
    assert h.wheel_speeds() == pytest.approx((0.0, 0.0), abs=1e-6)
    await h.stop()
