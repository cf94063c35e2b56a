"""An in-process Daemon on a FakeDriver in a scenario world, for integration tests.

In-process tests run on looptime's fast-forwarded loop clock.  Vision runs inline
(``DaemonOptions(vision_inline=True)``): looptime cannot fast-forward past a pending worker-thread
future (it waits for it in real time), so with the thread the virtual clock would crawl.  The fake
camera still renders in its own thread; that costs ~2 ms real time per frame.
"""

from __future__ import annotations

import asyncio
import math
import textwrap
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

from qbotd.config.robot import RobotConfig, load_robot_config
from qbotd.daemon.app import Daemon, DaemonOptions
from qbotd.drivers.fake.driver import FakeDriver
from qbotd.world.world import World

SMALL_CAMERA = [
    ("camera.width_px", 320),
    ("camera.height_px", 240),
    ("camera.fx_px", 262.5),
    ("camera.fy_px", 262.5),
    ("camera.cx_px", 159.5),
    ("camera.cy_px", 119.5),
    ("camera.rate_hz", 15.0),
]
"""A quarter-size Kinect at 15 Hz: the same optics, a quarter of the pixels (fast tests)."""

WALL_AHEAD = """
    name = "wall"
    description = "a wall 0.6 m ahead of the robot"
    [room]
    min_x_m = -3.0
    min_y_m = -3.0
    max_x_m = 1.0
    max_y_m = 3.0
    [[robots]]
    name = "qbot1"
    x_m = 0.2
    [target]
    motion = { kind = "static", x_m = -2.0, y_m = 2.0 }
"""
"""A scenario (TOML text for :func:`write_scenario`): a wall 0.6 m ahead of the robot."""

HIDDEN_BALL = """
    # the ball lies behind a wall of boxes: a robot in detection keeps turning
    name = "nothing"
    [room]
    min_x_m = -3.0
    min_y_m = -3.0
    max_x_m = 3.0
    max_y_m = 3.0
    [[robots]]
    name = "qbot1"
    [[boxes]]
    x_m = 1.8
    y_m = 0.0
    size_x_m = 0.3
    size_y_m = 1.6
    height_m = 0.6
    [target]
    motion = { kind = "static", x_m = 2.4, y_m = 0.0 }
"""
"""A scenario: the ball behind a wall of boxes, so a robot in detection keeps turning."""


def write_scenario(tmp_path: Path, body: str, name: str = "test") -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(textwrap.dedent(body))
    return path


def robot_config(scenario: Path | str, *overrides: tuple[str, Any], small: bool = True) -> RobotConfig:
    pairs: list[tuple[str, Any]] = [("fake.scenario", str(scenario))]
    if small:
        pairs += SMALL_CAMERA
    return load_robot_config(None, [*pairs, *overrides])


class Harness:
    """A running daemon plus its world, for assertions on both."""

    def __init__(self, daemon: Daemon, driver: FakeDriver, task: asyncio.Task[None]) -> None:
        self.daemon = daemon
        self.driver = driver
        self.task = task

    @property
    def world(self) -> World:
        assert self.driver.world is not None
        return self.driver.world

    @property
    def name(self) -> str:
        return self.driver.name

    def distance_to_target_m(self) -> float:
        pose = self.world.pose(self.name)
        target = self.world.target()
        return math.hypot(target.x_m - pose.x_m, target.y_m - pose.y_m)

    def wheel_speeds(self) -> tuple[float, float]:
        snap = self.world.snapshot(self.name)
        return snap.wheel_left_mps, snap.wheel_right_mps

    async def wait_for(self, what: Callable[[], bool], timeout_s: float, step_s: float = 0.05) -> float:
        """Wait (loop time) until ``what()``; return the loop time it took.  Fails on timeout."""
        loop = asyncio.get_running_loop()
        start = loop.time()
        while not what():
            if self.task.done():
                self.task.result()
                raise AssertionError("daemon ended")
            if loop.time() - start > timeout_s:
                raise AssertionError(f"not reached within {timeout_s} s (mode {self.daemon.mode}: {self.daemon.machine and self.daemon.machine.cause})")
            await asyncio.sleep(step_s)
        return loop.time() - start

    async def wait_mode(self, mode: str, timeout_s: float) -> float:
        return await self.wait_for(lambda: self.daemon.mode == mode, timeout_s)

    async def stop(self) -> None:
        await self.daemon.stop()
        await asyncio.wait_for(self.task, 5.0)


async def start_daemon(config: RobotConfig, *, options: DaemonOptions | None = None, **kwargs: Any) -> Harness:
    driver = FakeDriver(config)
    daemon = Daemon(config, driver, options=options or DaemonOptions(vision_inline=True, serve_socket=False), **kwargs)
    task = asyncio.create_task(daemon.run())
    return Harness(daemon, driver, task)


Waiter = Callable[[], Awaitable[None]]
