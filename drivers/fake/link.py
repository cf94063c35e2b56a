"""How a fake robot reaches its world: in the same process, or over ZeroMQ from another one.

Both links offer the same async operations (:class:`WorldLink`) so the fake base and camera do not
care where the world runs.  The in-process link advances the world to "now" on the event loop's
clock before every operation (so ``looptime``-fast-forwarded tests and a virtual-clock sim move
it); the remote link asks a ``qbotd world`` server, whose world time is its own clock (real time)
or whatever its lock-step controller made it.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Protocol

from qbotd.core.camera import CameraMount
from qbotd.core.robot import DriverLimits
from qbotd.world.scene import CameraPose, Scene
from qbotd.world.world import RobotSnapshot, World
from qbotd.worldio.client import WorldClient

LOCKSTEP_POLL_S = 0.005
"""Remote lock-step: how often (loop time) to look whether the world reached a camera tick."""


class WorldLink(Protocol):
    """The operations a fake robot needs from its world (times are world seconds)."""

    def now(self) -> float:
        """Best estimate of the world's current time."""

    async def command_wheels(self, robot: str, left_mps: float, right_mps: float) -> None: ...

    async def command_velocity(self, robot: str, linear_mps: float, angular_radps: float) -> None: ...

    async def stop(self, robot: str) -> None: ...

    async def snapshot(self, robot: str) -> RobotSnapshot: ...

    async def view(self, robot: str, mount: CameraMount) -> tuple[Scene, CameraPose]: ...

    async def wait_until(self, t_s: float) -> None:
        """Return once world time has reached ``t_s``."""

    async def close(self) -> None: ...


class LoopClock:
    """World time on the event loop's clock: ``loop.time() − t0``, t0 fixed at the first call.

    Share one instance between every driver of one in-process world so they agree on "now".
    """

    def __init__(self, start_s: float = 0.0) -> None:
        self._start_s = start_s
        self._t0: float | None = None

    def __call__(self) -> float:
        now = asyncio.get_running_loop().time()
        if self._t0 is None:
            self._t0 = now - self._start_s
        return now - self._t0


class LocalLink:
    """An in-process world, advanced lazily to ``clock()`` before every operation."""

    def __init__(self, world: World, clock: Callable[[], float]) -> None:
        self.world = world
        self.clock = clock

    def now(self) -> float:
        return self.clock()

    def _sync(self) -> World:
        self.world.advance_to(self.clock())
        return self.world

    async def command_wheels(self, robot: str, left_mps: float, right_mps: float) -> None:
        self._sync().command_wheels(robot, left_mps, right_mps)

    async def command_velocity(self, robot: str, linear_mps: float, angular_radps: float) -> None:
        self._sync().command_velocity(robot, linear_mps, angular_radps)

    async def stop(self, robot: str) -> None:
        self._sync().stop(robot)

    async def snapshot(self, robot: str) -> RobotSnapshot:
        return self._sync().snapshot(robot)

    async def view(self, robot: str, mount: CameraMount) -> tuple[Scene, CameraPose]:
        world = self._sync()
        return world.scene(robot), world.camera_pose(robot, mount)

    async def wait_until(self, t_s: float) -> None:
        delay = t_s - self.clock()
        if delay > 0:
            await asyncio.sleep(delay)
        self._sync()

    async def close(self) -> None:
        self._sync()


class RemoteLink:
    """A world served by ``qbotd world`` (see :mod:`qbotd.worldio.server`)."""

    def __init__(self, client: WorldClient) -> None:
        self.client = client
        self._rx_loop_s = 0.0

    def now(self) -> float:
        if self.client.lockstep:
            return self.client.world_t_s
        return self.client.world_t_s + max(0.0, asyncio.get_running_loop().time() - self._rx_loop_s)

    def _mark(self) -> None:
        self._rx_loop_s = asyncio.get_running_loop().time()

    async def hello(self, robot: str, limits: DriverLimits) -> tuple[str, ...]:
        reply = await self.client.hello(robot, limits)
        self._mark()
        return reply.robots

    async def command_wheels(self, robot: str, left_mps: float, right_mps: float) -> None:
        await self.client.command_wheels(robot, left_mps, right_mps)
        self._mark()

    async def command_velocity(self, robot: str, linear_mps: float, angular_radps: float) -> None:
        await self.client.command_velocity(robot, linear_mps, angular_radps)
        self._mark()

    async def stop(self, robot: str) -> None:
        await self.client.stop(robot)
        self._mark()

    async def snapshot(self, robot: str) -> RobotSnapshot:
        state = await self.client.state(robot)
        self._mark()
        return RobotSnapshot(state.pose, state.odometry, state.safety, state.battery, *state.command_mps, *state.wheels_mps)

    async def view(self, robot: str, mount: CameraMount) -> tuple[Scene, CameraPose]:
        state = await self.client.state(robot, scene=True)
        self._mark()
        assert state.scene is not None
        return state.scene, CameraPose.on(state.pose, mount)

    async def wait_until(self, t_s: float) -> None:
        while True:
            await self.client.status()
            self._mark()
            remaining = t_s - self.client.world_t_s
            if remaining <= 1e-9:
                return
            await asyncio.sleep(LOCKSTEP_POLL_S if self.client.lockstep else remaining)

    async def close(self) -> None:
        self.client.close()
