"""Review regressions: safety and camera faults that must stop the robot (fake driver, looptime)."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import pytest

from qbotd.daemon.app import DaemonOptions
from qbotd.testing.checkout import REPO
from qbotd.testing.daemon import WALL_AHEAD, robot_config, start_daemon, write_scenario

WALL_THEN_CLIFF = WALL_AHEAD + """
    [[events]]
    t_s = 6.0
    robot = "qbot1"
    kind = "cliff"
    side = "left"
    duration_s = 3.0
"""


@pytest.mark.looptime
async def test_cliff_rising_while_bumper_pressed_faults(tmp_path: Path) -> None:
    """A cliff that fires while a bumper is already pressed is a new safety event: fault, not stopped."""
    h = await start_daemon(robot_config(write_scenario(tmp_path, WALL_THEN_CLIFF), ("modes.initial_mode", "manual")))
    await h.wait_mode("manual", 10)
    while h.daemon.mode == "manual":
        h.daemon.socket_commands["drive"]({"linear_mps": 0.3, "angular_radps": 0.0})
        await asyncio.sleep(0.1)
        assert asyncio.get_running_loop().time() < 5.5
    assert h.daemon.mode == "stopped"
    assert h.world.time_s < 6.0 and any(n.startswith("bumper") for n in h.daemon.safety.active())
    events = h.daemon.counters.safety_events
    await h.wait_for(lambda: "cliff_left" in h.daemon.safety.active(), 5, step_s=0.005)
    assert any(n.startswith("bumper") for n in h.daemon.safety.active())  # still against the wall
    await h.wait_mode("fault", 1)
    assert h.daemon.machine is not None and "cliff_left" in h.daemon.machine.fault_reason
    assert h.daemon.counters.safety_events == events + 1
    await h.stop()


@pytest.mark.looptime
async def test_camera_stall_during_startup_does_not_start_the_search() -> None:
    """A camera that dies inside the start-up frame-rate window (after enough frames) is a camera fault."""
    config = robot_config(REPO / "config" / "scenarios" / "single.toml")
    h = await start_daemon(config, options=DaemonOptions(vision_inline=True, serve_socket=False, startup_rate_window_s=1.5))
    cam: Any = h.driver.camera
    original = cam.read_frame
    loop = asyncio.get_running_loop()
    first: list[float] = []
    unplugged = asyncio.Event()

    async def dying() -> Any:
        if first and loop.time() > first[0] + 0.6:
            await unplugged.wait()  # the Kinect stops answering
        frame = await original()
        first.append(loop.time())
        return frame

    cam.read_frame = dying
    await h.wait_for(lambda: h.daemon.ready, 10, step_s=0.01)
    assert h.daemon.camera_stalled
    await asyncio.sleep(1.0)
    assert h.daemon.mode == "fault"
    assert "camera" in h.daemon.status()["fault"]
    assert h.wheel_speeds() == pytest.approx((0.0, 0.0), abs=1e-3)
    await h.stop()


class _HangingPipeline:
    """The real pipeline, until ``hang`` is set: then ``process`` blocks its worker thread until
    ``release`` is set (a wedged OpenCV call, a deadlocked driver buffer)."""

    def __init__(self, inner: Any) -> None:
        import threading

        self.inner = inner
        self.hang = threading.Event()
        self.release = threading.Event()

    def process(self, frame: Any) -> Any:
        if self.hang.is_set():
            self.release.wait(10.0)
        return self.inner.process(frame)

    def apply_calibration(self, cal: Any) -> None:
        self.inner.apply_calibration(cal)

    def maintain(self) -> bool:
        return bool(self.inner.maintain())


async def test_hung_vision_thread_faults_and_stops_then_recovers() -> None:
    """Frames keep arriving but the pipeline holds one: after ``vision_stall_s`` the daemon faults
    and stops the wheels (it would otherwise drive on the last perception); results resuming
    bring it back to detection.  Real worker thread, real time (looptime cannot skip a pending
    thread future)."""
    from qbotd.perception.pipeline import VisionPipeline

    config = robot_config(REPO / "config" / "scenarios" / "single.toml")
    inner = VisionPipeline(config.vision, config.camera.intrinsics(), config.camera.mount())
    pipeline = _HangingPipeline(inner)
    h = await start_daemon(config, options=DaemonOptions(serve_socket=False, vision_stall_s=0.5), pipeline=pipeline)
    await h.wait_for(lambda: h.daemon.mode == "detection" and abs(h.wheel_speeds()[0]) > 0.05, 15, step_s=0.02)
    pipeline.hang.set()
    await h.wait_mode("fault", 3)
    assert h.daemon.vision_stalled and "vision" in h.daemon.status()["fault"]
    await h.wait_for(lambda: h.wheel_speeds() == pytest.approx((0.0, 0.0), abs=1e-3), 1, step_s=0.02)
    assert h.daemon.check_mode("detection") is not None  # refused while vision is wedged
    pipeline.hang.clear()
    pipeline.release.set()
    await h.wait_mode("detection", 3)
    assert not h.daemon.vision_stalled
    await h.stop()
