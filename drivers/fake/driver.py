"""The fake driver: one robot of the simulated world behind the real driver contracts.

``FakeDriver(config)`` is the registry's factory (``[robot] driver = "fake"``).  Where its world
lives is ``[fake] world_endpoint`` (the driver's own table, validated by :class:`FakeSettings`): "" builds an in-process :class:`~qbotd.world.world.World` from
``[fake] scenario`` (default ``config/scenarios/demo.toml``); ``tcp://…`` joins a ``qbotd world``
server shared with other robot processes.  ``FakeDriver.in_world(config, world, clock)`` puts
several drivers into one in-process world (``qbotd sim``).

The base behaves like the Kobuki: commands are saturated keeping curvature and ramped by the
acceleration limits, the world stops the wheels when commands stop for ``command_timeout_s``, and
feedback (odometry, safety, battery) is polled at 50 Hz so safety listeners fire as soon as a
bumper, cliff or wheel-drop sensor changes.  The camera delivers frames on the world's
``1/rate_hz`` ticks, rendered from the robot's view in a worker thread.  All stamps are world
time, which is what :meth:`FakeDriver.clock` returns.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import zlib
from collections.abc import Callable
from typing import Annotated, Any, Protocol

import msgspec

from qbotd.config.robot import RobotConfig
from qbotd.core.camera import CameraIntrinsics
from qbotd.core.errors import ConfigError
from qbotd.core.logsetup import get_logger
from qbotd.core.robot import (
    LED_COLORS,
    SOUNDS,
    BatteryState,
    DepthImage,
    DriverLimits,
    Odometry,
    RgbdFrame,
    RgbImage,
    SafetyState,
)
from qbotd.drivers.contracts import SafetyListener
from qbotd.drivers.fake.link import LocalLink, LoopClock, RemoteLink, WorldLink
from qbotd.world.scenario import load_scenario, resolve_scenario_path
from qbotd.world.scene import CameraPose, Scene
from qbotd.world.world import World
from qbotd.worldio.client import WorldClient, WorldLinkError

FEEDBACK_PERIOD_S = 0.02
"""The Kobuki streams feedback every 20 ms; the fake polls its world as often."""

log = get_logger("driver.fake")


class FrameRenderer(Protocol):
    """What the camera needs from :class:`qbotd.world.render.Renderer`."""

    def render(self, scene: Scene, camera: CameraPose) -> tuple[RgbImage, DepthImage]: ...


def _safety_key(state: SafetyState) -> tuple[str, ...]:
    return tuple(state.active())


class FakeBase:
    """The simulated Kobuki base of one robot."""

    def __init__(self, name: str, limits: DriverLimits, link: WorldLink) -> None:
        self.name = name
        self._limits = limits
        self._link = link
        self._listeners: list[SafetyListener] = []
        self.listener_errors = 0
        """Safety listeners that raised (logged; the others still ran)."""
        self.poll_errors = 0
        """Feedback polls that failed unexpectedly (logged; wheels stopped; polling went on)."""
        self._feedback_ok = True
        self._safety = SafetyState()
        self._closed = False
        self.commands = 0
        self.leds = ("off", "off")
        """What LED1/LED2 show (the fake has no LEDs: status and the live view show these)."""
        self.sounds: list[str] = []
        """Every sound sequence played, oldest first (at most 100)."""

    @property
    def limits(self) -> DriverLimits:
        return self._limits

    async def set_leds(self, led1: str, led2: str) -> None:
        for colour in (led1, led2):
            if colour not in LED_COLORS:
                raise ValueError(f"LED colour must be one of {', '.join(LED_COLORS)}, got {colour!r}")
        self.leds = (led1, led2)

    async def play_sound(self, sequence: str) -> None:
        if sequence not in SOUNDS:
            raise ValueError(f"sound must be one of {', '.join(SOUNDS)}, got {sequence!r}")
        self.sounds = [*self.sounds[-99:], sequence]

    async def set_velocity(self, linear_mps: float, angular_radps: float) -> None:
        if await self._accept("set_velocity", linear_mps, angular_radps):
            await self._link.command_velocity(self.name, linear_mps, angular_radps)

    async def set_wheel_speeds(self, left_mps: float, right_mps: float) -> None:
        if await self._accept("set_wheel_speeds", left_mps, right_mps):
            await self._link.command_wheels(self.name, left_mps, right_mps)

    async def _accept(self, what: str, a: float, b: float) -> bool:
        """Gate a command: non-finite → stop the wheels, then raise; closed → ignore; safety
        feedback failing → stop instead."""
        if not (math.isfinite(a) and math.isfinite(b)):
            await self.stop()
            raise ValueError(f"{what}: non-finite command ({a}, {b}); wheels stopped")
        if self._closed:
            return False
        if not self._feedback_ok:  # blind to the safety sensors: hold still until a poll succeeds
            await self.stop()
            return False
        self.commands += 1
        return True

    async def stop(self) -> None:
        await self._link.stop(self.name)

    async def read_odometry(self) -> Odometry:
        return (await self._link.snapshot(self.name)).odometry

    async def read_safety(self) -> SafetyState:
        state = (await self._link.snapshot(self.name)).safety
        self._update_safety(state)
        return state

    async def read_battery(self) -> BatteryState:
        return (await self._link.snapshot(self.name)).battery

    def add_safety_listener(self, listener: SafetyListener) -> None:
        self._listeners.append(listener)

    def info(self) -> dict[str, object]:
        return {
            "model": "fake QBot2 (simulated Kobuki)",
            "robot": self.name,
            "link": "remote" if isinstance(self._link, RemoteLink) else "in-process",
            "closed": self._closed,
            "wheel_base_m": self._limits.wheel_base_m,
            "max_wheel_speed_mps": self._limits.max_wheel_speed_mps,
            "leds": list(self.leds),
            "sounds_played": len(self.sounds),
        }

    def _update_safety(self, state: SafetyState) -> None:
        changed = _safety_key(state) != _safety_key(self._safety)
        self._safety = state
        if changed:
            for listener in list(self._listeners):
                try:
                    listener(state)
                except Exception:  # a listener's bug must not stop the feedback loop (as on the QBot2)
                    self.listener_errors += 1
                    log.exception("safety_listener_failed", robot=self.name)

    async def poll(self) -> None:
        """Feedback loop: read the world every 20 ms and fire listeners on safety changes."""
        while True:
            try:
                await self.read_safety()
                self._feedback_ok = True
            except WorldLinkError as exc:
                log.warning("world link", robot=self.name, error=str(exc))
            except Exception:
                # Anything else is a bug.  Ending the poll would end the safety feed while the
                # wheels still turn, so stop them and refuse motion until a poll succeeds again
                # (as the QBot2 does while its serial link is down), report, and keep polling.
                self._feedback_ok = False
                self.poll_errors += 1
                log.exception("feedback_poll_failed", robot=self.name)
                with contextlib.suppress(Exception):
                    await self.stop()
            await asyncio.sleep(FEEDBACK_PERIOD_S)

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(WorldLinkError):
            await self.stop()


class FakeSettings(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """The fake driver's own ``[fake]`` table: which world, which robot in it, how noisy."""

    scenario: str = ""
    """Scenario TOML for an in-process world; "" = the default demo scenario."""
    world_endpoint: str = ""
    """``tcp://host:port`` of a ``qbotd world`` server; "" = run the world in-process."""
    name: str = ""
    """This robot's name in the scenario; "" = the robot id."""
    seed: Annotated[int, msgspec.Meta(ge=0)] = 0


CAMERA_KINDS = ("fake", "none")
"""``camera.kind`` values the fake driver serves: the synthetic Kinect, or no camera."""


CAMERA_FAULTS = frozenset({"", "repeat", "invalid"})


class FakeCamera:
    """The synthetic Kinect: frames on the world's ``1/rate_hz`` ticks, rendered off the loop."""

    def __init__(
        self, name: str, config: RobotConfig, link: WorldLink, renderer: FrameRenderer | None = None, seed: int = 0
    ) -> None:
        self.name = name
        self._intrinsics = config.camera.intrinsics()
        self._mount = config.camera.mount()
        self._period_s = 1.0 / config.camera.rate_hz
        self._link = link
        self._seed = zlib.crc32(name.encode()) ^ seed  # independent noise per robot
        self._renderer = renderer
        self._seq = 0
        self._last_tick = -1
        self._lock = asyncio.Lock()
        self._fault = ""
        self._last_frame: RgbdFrame | None = None

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self._intrinsics

    def inject_fault(self, kind: str) -> None:
        """Make the camera misbehave as real ones do (tests, ``qbotd bench faults``): "repeat"
        delivers the last frame again and again (same ``seq`` and ``stamp_s``) at the frame rate,
        "invalid" delivers frames whose depth image does not match the RGB one; "" = healthy."""
        if kind not in CAMERA_FAULTS:
            raise ValueError(f"unknown camera fault {kind!r} (known: {', '.join(sorted(CAMERA_FAULTS))})")
        self._fault = kind

    def _get_renderer(self) -> FrameRenderer:
        if self._renderer is None:
            from qbotd.world.render import Renderer

            self._renderer = Renderer(self._intrinsics, seed=self._seed)
        return self._renderer

    async def read_frame(self) -> RgbdFrame:
        async with self._lock:
            tick = max(self._last_tick + 1, math.floor(self._link.now() / self._period_s + 1e-9) + 1)
            await self._link.wait_until(tick * self._period_s)
            scene, pose = await self._link.view(self.name, self._mount)
            self._last_tick = max(tick, math.floor(scene.stamp_s / self._period_s + 1e-9))
            renderer = self._get_renderer()
            if self._fault == "repeat" and self._last_frame is not None:
                return self._last_frame
            rgb, depth = await asyncio.to_thread(renderer.render, scene, pose)
            self._seq += 1
            if self._fault == "invalid":
                depth = depth[: depth.shape[0] // 2]
            frame = RgbdFrame(rgb, depth, scene.stamp_s, self._seq, self._intrinsics)
            self._last_frame = frame
            return frame


class FakeDriver:
    """A simulated QBot2: base + optional camera in a fake world (see the module docstring)."""

    def __init__(
        self,
        config: RobotConfig,
        world: World | None = None,
        clock: Callable[[], float] | None = None,
        renderer: FrameRenderer | None = None,
    ) -> None:
        self.config = config
        self.settings = settings = self.check_config(config)
        self.name = settings.name or config.robot.id
        self._limits = config.limits
        self._remote = bool(settings.world_endpoint) and world is None
        self._owns_world = world is None and not self._remote
        self.world: World | None = world
        if self._owns_world:
            path = resolve_scenario_path(settings.scenario)
            scenario = load_scenario(path, robot_radius_m=self._limits.robot_radius_m)
            self.world = World(scenario, self._limits, seed=settings.seed)
        link: WorldLink
        if self.world is not None:
            if self.name not in self.world.robot_names:
                source = settings.scenario or str(resolve_scenario_path(""))
                known = ", ".join(self.world.robot_names) or "none"
                raise ConfigError(f"{source}: robot {self.name!r} is not in the scenario (robots: {known}); set fake.name or robot.id")
            self.world.set_limits(self.name, self._limits)
            self._clock: Callable[[], float] = clock or LoopClock(self.world.time_s)
            link = LocalLink(self.world, self._clock)
        else:
            remote = RemoteLink(WorldClient(settings.world_endpoint))
            self._clock = remote.now
            link = remote
        self._link = link
        self._base = FakeBase(self.name, self._limits, link)
        self._camera = (
            FakeCamera(self.name, config, link, renderer, seed=settings.seed) if config.camera.kind != "none" else None
        )
        self._poller: asyncio.Task[None] | None = None
        self._closed = False

    @staticmethod
    def check_config(config: RobotConfig) -> FakeSettings:
        """The driver's own ``[fake]`` table, validated, and ``camera.kind`` checked."""
        if config.camera.kind not in CAMERA_KINDS:
            raise ConfigError(
                f"{config.source or 'robot config'}: camera.kind: the fake driver serves {' or '.join(CAMERA_KINDS)}, "
                f"got {config.camera.kind!r}"
            )
        return config.driver_settings("fake", FakeSettings)

    @classmethod
    def in_world(
        cls, config: RobotConfig, world: World, clock: Callable[[], float] | None = None, renderer: FrameRenderer | None = None
    ) -> FakeDriver:
        """A driver for robot ``[fake] name`` (or ``config.robot.id``) in an existing world.

        Give every driver of one world the same ``clock`` (e.g. one :class:`LoopClock`).
        """
        return cls(config, world, clock, renderer)

    @property
    def base(self) -> FakeBase:
        return self._base

    @property
    def camera(self) -> FakeCamera | None:
        return self._camera

    @property
    def remote(self) -> bool:
        return self._remote

    def clock(self) -> float:
        """The driver's time base: world seconds (every stamp it returns is on this clock)."""
        return self._clock()

    async def start(self) -> None:
        """Join the world (remote: say hello, check the name) and start the 50 Hz feedback poll."""
        if self._poller is not None:
            return
        if isinstance(self._link, RemoteLink):
            try:
                await self._link.hello(self.name, self._limits)
            except WorldLinkError as exc:
                if exc.code == "unknown_robot":
                    raise ConfigError(f"fake.world_endpoint {self.settings.world_endpoint}: {exc}") from None
                raise
        else:
            self._clock()  # pins the loop clock's origin now
        await self._base.read_safety()
        self._poller = asyncio.get_running_loop().create_task(self._base.poll(), name=f"fake-feedback-{self.name}")

    async def close(self) -> None:
        """Stop the wheels, end the feedback poll, release the link.  Idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._poller is not None:
            self._poller.cancel()
            try:
                await self._poller
            except asyncio.CancelledError:
                task = asyncio.current_task()
                if task is not None and task.cancelling():
                    raise
            self._poller = None
        await self._base.close()
        await self._link.close()

    def info(self) -> dict[str, Any]:
        return {**self._base.info(), "scenario": self.settings.scenario or "demo"}
