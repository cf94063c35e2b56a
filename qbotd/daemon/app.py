"""The per-robot daemon: one supervised ``asyncio.TaskGroup`` of named tasks.

::

    camera ──capture──▶ [latest frame] ──vision (worker thread)──▶ [latest perception]
                                                                          │ wake
    driver safety listener ──▶ safety ──stop wheels──┐                    ▼
    modes (startup checks, then the AsyncMachine) ◀──┴── requests ── control (fixed rate) ──▶ base
    status (battery/safety/pose → telemetry)      socket (NDJSON)      components (mesh, …)

Everything runs on the running event loop's clock (``loop.time()``, ``asyncio.sleep``,
``asyncio.timeout``), so a fast-forwarding loop (looptime, ``qbotd sim``) runs the daemon faster
than real time.  Nothing process-global happens here — no signals, no logging setup, no
sd_notify: ``qbotd run`` does those and hooks in through :attr:`Daemon.on_ready`,
:attr:`Daemon.on_tick` and :attr:`Daemon.on_mode`.

A task that raises brings the robot to a safe stop (wheels zero, driver closed) and :meth:`run`
raises :class:`DaemonCrashed`; :meth:`stop` ends :meth:`run` normally.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from qbotd.behaviors.modes import ManualCommand, ModeContext, TargetMemory
from qbotd.config.robot import RobotConfig
from qbotd.core.commands import STOP, VelocityCommand
from qbotd.core.errors import QbotdError
from qbotd.core.kinematics import limit_command
from qbotd.core.logsetup import get_logger
from qbotd.core.robot import BatteryState, Odometry, RgbdFrame, SafetyState
from qbotd.core.views import EstimateView
from qbotd.daemon.battery import BatteryGuard, low_battery_mode
from qbotd.daemon.capture import CameraCapture
from qbotd.daemon.commands import operator_commands
from qbotd.daemon.control_loop import ControlLoop
from qbotd.daemon.control_socket import ControlServer, Handler, RequestError
from qbotd.daemon.extension import Component, DaemonSnapshot
from qbotd.daemon.live_params import LiveParameters
from qbotd.daemon.machine import FAULT, STARTUP, ModeEnv, ModeMachine, ModeSpec, default_modes
from qbotd.daemon.parts import DaemonPart
from qbotd.daemon.recalibration import Recalibration, calibration_path
from qbotd.daemon.safety import SAFE_MODES, SafetyMonitor, SensingWatch
from qbotd.daemon.signals import RobotSignals
from qbotd.daemon.startup import build_pipeline, first_mode, startup_checks
from qbotd.daemon.status import DaemonCounters, build_status, obstacles_dict, target_dict
from qbotd.daemon.vision_task import PerceptionPipeline, Processed, VisionWorker
from qbotd.drivers.contracts import Driver
from qbotd.telemetry import sink as tm
from qbotd.telemetry.sink import NullSink, TelemetrySink


class DaemonCrashed(QbotdError):
    """A daemon task failed; the wheels were stopped and the driver closed."""


@dataclass(frozen=True, slots=True)
class DaemonOptions:
    """In-process knobs (not in robot.toml: they depend on how the daemon is hosted)."""

    vision_inline: bool = False
    """Run vision on the event loop instead of the worker thread.  For fast-forwarded clocks
    (looptime, ``qbotd sim``): a worker thread runs in real time, so with it the virtual clock can
    only advance as fast as the thread finishes."""
    serve_socket: bool = True
    socket_path: Path | None = None
    """Overrides ``config.socket_path()``."""
    status_period_s: float = 0.1
    battery_period_s: float = 1.0
    image_period_s: float = 0.5
    """Camera images go to telemetry at most this often."""
    startup_rate_window_s: float = 0.5
    """How long startup measures the camera's frame rate."""
    recalibration_settle_s: float = 0.3
    """Recalibration ignores frames for this long after entry (the robot is still braking)."""
    calibration_out: Path | None = None
    """Where recalibration saves; default ``vision.calibration_file`` or next to the socket."""
    status_rate_limit_hz: float = 50.0
    """``status`` requests answered per second, all clients together (a reply costs ~1 ms of the
    loop; more requests than this get a cheap "rate limit" error instead)."""
    config_path: Path | None = None
    """The robot.toml this config came from: ``param set --persist`` writes the override file beside it."""
    vision_stall_s: float = 1.0
    """A frame in the vision pipeline for longer than this (it takes ~1 ms) is a vision fault:
    the behaviors would otherwise keep driving on the last perception."""


class Daemon:
    """One robot's daemon, constructible in-process from a config and a driver."""

    def __init__(
        self,
        config: RobotConfig,
        driver: Driver,
        *,
        sink: TelemetrySink | None = None,
        components: Sequence[Component] = (),
        modes: Sequence[ModeSpec] = (),
        pipeline: PerceptionPipeline | None = None,
        options: DaemonOptions = DaemonOptions(),
    ) -> None:
        self.config = config
        self.driver = driver
        self.sink: TelemetrySink = sink or NullSink()
        self.options = options
        self.params = LiveParameters(options.config_path)
        self.signals = RobotSignals()
        self.power = BatteryGuard()
        self.parts: list[DaemonPart] = [self.params, self.signals, self.power]
        """Built-in parts (live parameters, signals, the battery policy): they run like components
        but are the daemon's own, so they get the daemon itself rather than a ComponentHost."""
        self.components = list(components)
        self.robot_id = config.robot.id
        self.log = get_logger("daemon", robot_id=self.robot_id)
        self.has_camera = config.camera.kind != "none" and driver.camera is not None
        self.limits = driver.base.limits
        self.mode_specs = [*default_modes(), low_battery_mode(), *modes]
        self.machine: ModeMachine | None = None
        self.loop = ControlLoop(config.control.rate_hz, self._tick)
        self.capture: CameraCapture | None = None
        self.vision: VisionWorker | None = None
        if self.has_camera:
            assert driver.camera is not None
            self.capture = CameraCapture(
                driver.camera,
                frame_timeout_s=config.camera.frame_timeout_s,
                rate_hz=config.camera.rate_hz,
                first_frame_timeout_s=config.modes.startup_frame_timeout_s,
                on_stall=self._camera_stall,
                on_resume=self._camera_resumed,
                max_repeats=config.camera.max_invalid_frames,
            )
            self.vision = VisionWorker(
                self.capture.frames,
                inline=options.vision_inline,
                thread_name=f"vision-{self.robot_id}",
                on_perception=self._perceived,
                after_frame=self._recalibrate_step,
                invalid_limit=config.camera.max_invalid_frames,
                on_invalid=self._camera_invalid,
                on_valid=self._camera_valid,
            )
            self.vision.pipeline = pipeline
        self.latest: Processed | None = None
        """The newest perception the control loop took (``.perception``, ``.local``, ``.arrival_s``)."""
        self.memory = TargetMemory()
        self.odometry: Odometry | None = None
        self.battery: BatteryState | None = None
        self.manual: ManualCommand | None = None
        self.last_command = STOP
        self.last_wheels = (0.0, 0.0)
        self.counters = DaemonCounters()
        self.safety_monitor = SafetyMonitor(
            driver.base, self.sink, self.robot_id, self.counters, mode=lambda: self.mode, wheels_stopped=self._stopped
        )
        self.sensing: SensingWatch | None = None
        """Camera/vision faults (made with the machine in :meth:`start`)."""
        self.estimate_source: Callable[[], EstimateView | None] | None = None
        """Set by the fleet component: the fused target estimate behaviors see as ``ctx.estimate``."""
        self.context_sources: dict[str, Callable[[], object]] = {}
        """Extra behavior inputs: ``ctx.extras[key] = source()`` every tick (e.g. ``"peers"``)."""
        self.status_sections: dict[str, Callable[[], Any]] = {"peers": lambda: []}
        """Extra ``status`` keys; a component replaces ``peers`` with its own provider."""
        self.socket_commands: dict[str, Handler] = {}
        """Control-socket commands; a component may add its own in ``start`` (e.g. ``fleet``)."""
        self.mode_guards: list[Callable[[str], str | None]] = []
        """Extra entry checks for every mode: a reason to refuse it, or ``None`` (e.g. the battery policy)."""
        self.on_ready: list[Callable[[str], object]] = []
        """Called once with the first mode after startup passed."""
        self.on_mode: list[Callable[[str, str, str], object]] = []
        """Called with (mode, previous, cause) on every mode change."""
        self.on_tick: list[Callable[[float], object]] = []
        """Called after every control tick with the loop time (e.g. the systemd watchdog)."""
        self.ready = False
        self.started_s = math.nan
        self.crash: str | None = None
        self._server: ControlServer | None = None
        self._stop_event: asyncio.Event | None = None
        self._last_image_s = -math.inf
        self._started = False
        self._closed = False
        self._tasks_running: list[asyncio.Task[Any]] = []
        self.socket_path = options.socket_path or config.socket_path()
        self.recalibration = Recalibration(
            lambda: self.config, driver.camera, self.counters, path=self.calibration_path,
            settle_s=options.recalibration_settle_s,
        )
        self.socket_commands.update(
            operator_commands(
                robot_id=self.robot_id, status=self.status, mode=lambda: self.mode, request_mode=self.request_mode,
                specs=self.mode_specs, link_state=lambda: self.driver.base.info().get("link"),
                limits=self.limits, manual_expiry_s=lambda: self.config.modes.manual_command_expiry_s, set_manual=self._set_manual,
            )
        )

    # -- lifecycle ------------------------------------------------------------------------------

    async def start(self) -> None:
        """Start the driver, bind the control socket and start components (idempotent)."""
        if self._started:
            return
        self._started = True
        loop = asyncio.get_running_loop()
        self.started_s = loop.time()
        self._stop_event = asyncio.Event()
        self.machine = ModeMachine(
            self.mode_specs, self._mode_env, loop.time, camera=self.has_camera, config=self.config
        )
        self.machine.listeners.append(self._mode_changed)
        self.sensing = SensingWatch(self.machine, self.loop.wake, self.robot_id)
        try:
            await self.driver.start()
            self.driver.base.add_safety_listener(self.safety_monitor.latch)
            if self.options.serve_socket:
                self._server = ControlServer(
                    self.socket_path, self.socket_commands, rate_limits={"status": self.options.status_rate_limit_hz}
                )
                await self._server.start()
            for part in self.parts:
                await part.start(self)
            for component in self.components:
                await component.start(_Host(self))
        except BaseException:
            await self._shutdown()
            raise
        self.log.info(
            "daemon started",
            driver=self.driver.name,
            camera=self.config.camera.kind if self.has_camera else "none",
            socket=str(self.socket_path) if self._server else None,
        )

    async def stop(self) -> None:
        """Ask :meth:`run` to finish (wheels zero, driver closed); safe from any task or callback."""
        if self._stop_event is not None:
            self._stop_event.set()
        if not self._started:
            await self._shutdown()

    def request_stop(self) -> None:
        """Synchronous :meth:`stop` for signal handlers."""
        if self._stop_event is not None:
            self._stop_event.set()

    async def run(self) -> None:
        """Run every task until :meth:`stop`; raises :class:`DaemonCrashed` if one fails."""
        await self.start()
        task = asyncio.current_task()
        cancelling = task.cancelling() if task is not None else 0
        try:
            async with asyncio.TaskGroup() as group:
                self._tasks_running = [
                    group.create_task(coro, name=f"{self.robot_id}:{name}") for name, coro in self._tasks()
                ]
                group.create_task(self._watch_stop(), name=f"{self.robot_id}:stop-watch")
        except* Exception as eg:
            # Python 3.11's TaskGroup leaves the parent's cancel request pending when a child
            # fails; take it back so the shutdown below can still await the driver.
            while task is not None and task.cancelling() > cancelling:
                task.uncancel()
            self.crash = "; ".join(f"{type(e).__name__}: {e}" for e in eg.exceptions)
            for exc in eg.exceptions:
                self.log.error(
                    "task crashed, stopping the robot",
                    error=f"{type(exc).__name__}: {exc}",
                    traceback="".join(traceback.format_exception(exc)),
                )
            await self._shutdown()
            raise DaemonCrashed(self.crash) from eg.exceptions[0]
        finally:
            await self._shutdown()

    def _tasks(self) -> list[tuple[str, Any]]:
        assert self.machine is not None
        tasks: list[tuple[str, Any]] = [
            ("safety", self.safety_monitor.run(self.machine)),
            ("modes", self._modes_task()),
            ("control", self.loop.run()),
            ("status", self._status_task()),
        ]
        if self.capture is not None and self.vision is not None:
            tasks += [("capture", self.capture.run()), ("vision", self.vision.run())]
        if self._server is not None:
            tasks.append(("socket", self._server.serve_forever()))
        supervised: list[DaemonPart | Component] = [*self.parts, *self.components]
        tasks += [(f"component:{c.name}", c.run()) for c in supervised]
        return tasks

    async def _watch_stop(self) -> None:
        """Ends the TaskGroup normally on :meth:`stop`: wheels first, then cancel the tasks."""
        assert self._stop_event is not None
        await self._stop_event.wait()
        self.log.info("stop requested")
        with contextlib.suppress(Exception):
            async with asyncio.timeout(0.3):
                await self.driver.base.stop()
        for running in self._tasks_running:
            running.cancel()

    async def _shutdown(self) -> None:
        """Wheels zero, components and driver closed, socket removed.  Idempotent, bounded."""
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):
            async with asyncio.timeout(0.3):
                await self.driver.base.stop()
        self.last_command = STOP
        supervised: list[DaemonPart | Component] = [*self.parts, *self.components]
        for component in supervised:
            try:
                async with asyncio.timeout(0.3):
                    await component.stop()
            except Exception as exc:
                self.log.warning("component stop failed", component=component.name, error=repr(exc))
        if self._server is not None:
            await self._server.close()
        try:
            async with asyncio.timeout(0.5):
                await self.driver.close()
        except Exception as exc:
            self.log.warning("driver close failed", error=repr(exc))
        if self.vision is not None:
            self.vision.close()
        self.log.info("daemon stopped", final_command=[self.last_command.linear_mps, self.last_command.angular_radps])

    # -- modes ----------------------------------------------------------------------------------

    def _mode_env(self, previous: str, cause: str) -> ModeEnv:
        return ModeEnv(self.config, self.limits, previous, cause)

    def mode_env_now(self) -> ModeEnv:
        """The env the active mode was entered with, on the current config (live parameters)."""
        assert self.machine is not None
        return self._mode_env(self.machine.previous, self.machine.cause)

    def _mode_changed(self, mode: str, previous: str, cause: str) -> None:
        now = asyncio.get_running_loop().time()
        self.sink.record(tm.topic(self.robot_id, tm.MODE), now, {"mode": mode, "previous": previous, "cause": cause})
        if mode == "recalibration":
            self.recalibration.start(now)
        elif previous == "recalibration":
            self.recalibration.cancel()
        if mode != "manual":
            self.manual = None
        for listener in self.on_mode:
            listener(mode, previous, cause)

    @property
    def mode(self) -> str:
        return self.machine.mode if self.machine is not None else STARTUP

    def check_mode(self, mode: str) -> str | None:
        """Why ``mode`` may not be entered now, or ``None``."""
        if mode in (FAULT, STARTUP):
            return f"{mode} cannot be requested"
        if self.mode == STARTUP:
            return "startup has not finished"
        if self.machine is not None and self.machine.fault_reason.startswith("startup"):
            return f"startup failed ({self.machine.fault_reason}); restart the daemon"
        if self.safety.triggered and mode not in SAFE_MODES:
            return f"safety sensor active: {', '.join(self.safety.active())}"
        if self.camera_stalled and mode not in SAFE_MODES - {"recalibration"}:
            return "camera fault: no frames"
        if self.vision_stalled and mode not in SAFE_MODES - {"recalibration"}:
            return "vision fault: the pipeline is not returning results"
        for guard in self.mode_guards:
            reason = guard(mode)
            if reason is not None:
                return reason
        spec = next((s for s in self.mode_specs if s.name == mode), None)
        if spec is not None and spec.entry_check is not None:
            return spec.entry_check(self.snapshot())
        return None

    def request_mode(self, name: str, cause: str = "operator") -> str:
        """Operator/extension request: returns the resolved mode or raises ``RequestError``."""
        assert self.machine is not None
        try:
            mode = self.machine.resolve(name)
        except KeyError as exc:
            raise RequestError(str(exc.args[0])) from None
        reason = self.check_mode(mode)
        if reason is not None:
            raise RequestError(f"cannot enter {mode}: {reason}")
        self.machine.request(mode, cause)
        return mode

    async def _modes_task(self) -> None:
        assert self.machine is not None
        reason = await startup_checks(
            self.driver.base, self.config.modes, self.capture, self.vision,
            build_pipeline=lambda: self.build_pipeline(self.config),
            rate_window_s=self.options.startup_rate_window_s, readings=self._startup_readings,
        )
        if reason is not None:
            await self.machine.apply(FAULT, f"startup: {reason}")
        else:
            initial, cause, unavailable = first_mode(
                self.config.modes.initial_mode, self.machine.specs, self.safety, self.camera_stalled
            )
            if unavailable:
                self.log.warning("initial mode unavailable", initial_mode=self.config.modes.initial_mode, reason="no camera")
            await self.machine.apply(initial, cause)
            self.ready = True
            for listener in self.on_ready:
                listener(initial)
        await self.machine.run()

    def build_pipeline(self, config: RobotConfig) -> PerceptionPipeline:
        """The vision pipeline for ``config`` (run in the vision thread: it loads the calibration)."""
        return build_pipeline(config, self.driver.camera, self.limits)

    def _startup_readings(self, battery: BatteryState, safety: SafetyState) -> None:
        self.battery = battery
        self.safety_monitor.state = safety

    # -- capture and vision ---------------------------------------------------------------------

    @property
    def safety(self) -> SafetyState:
        """The latest safety state (driver callback, startup read, periodic poll)."""
        return self.safety_monitor.state

    def _stopped(self, command: VelocityCommand) -> None:
        self.last_command = command

    @property
    def camera_stalled(self) -> bool:
        """No usable frames: none at all for the stall timeout, or only invalid ones."""
        stalled = self.capture is not None and self.capture.stalled
        return stalled or (self.vision is not None and self.vision.invalid)

    @property
    def vision_stalled(self) -> bool:
        """The vision pipeline has held one frame longer than ``options.vision_stall_s``."""
        return self.sensing is not None and self.sensing.vision_stalled

    @property
    def pipeline(self) -> PerceptionPipeline | None:
        return self.vision.pipeline if self.vision is not None else None

    def _camera_stall(self, reason: str) -> None:
        if self.sensing is not None:
            self.sensing.fault("camera", reason)

    def _camera_resumed(self) -> None:
        if self.sensing is not None and not self.camera_stalled:
            self.sensing.resumed("camera", "camera frames resumed")

    def _camera_invalid(self, reason: str) -> None:
        if self.sensing is not None:
            self.sensing.fault("camera", reason)

    def _camera_valid(self) -> None:
        if self.sensing is not None and not self.camera_stalled:
            self.sensing.resumed("camera", "camera frames valid again")

    def _perceived(self, processed: Processed, frame: RgbdFrame) -> None:
        """A new perception: run a control tick now, and record it."""
        self.loop.wake()
        now, p = processed.done_s, processed.perception
        t = p.target
        self.sink.record(tm.topic(self.robot_id, tm.TARGET), now, target_dict(t))
        self.sink.record(tm.topic(self.robot_id, tm.OBSTACLES), now, obstacles_dict(p.obstacles))
        if now - self._last_image_s >= self.options.image_period_s:
            self._last_image_s = now
            marks = [{"u_px": t.u_px, "v_px": t.v_px, "radius_px": t.radius_px}] if t.detected else []
            self.sink.record_image(tm.topic(self.robot_id, tm.IMAGE), now, frame.rgb, marks, depth_mm=frame.depth_mm)

    # -- recalibration --------------------------------------------------------------------------

    @property
    def calibration_save_error(self) -> str:
        """Why the last recalibration could not be saved ("" = it was, or none ran)."""
        return self.recalibration.save_error

    def calibration_path(self) -> Path:
        """Where recalibration saves: ``options.calibration_out``, ``vision.calibration_file`` or
        next to the socket."""
        return calibration_path(self.config, self.options.calibration_out, self.socket_path)

    async def _recalibrate_step(self, frame: RgbdFrame, processed: Processed) -> None:
        if self.vision is not None and self.machine is not None:
            await self.recalibration.step(frame, processed, self.vision, self.machine)

    # -- control --------------------------------------------------------------------------------

    def context(self, now: float) -> ModeContext:
        """What the active behavior sees this tick."""
        latest = self.latest
        estimate = self.estimate_source() if self.estimate_source is not None else None
        return ModeContext(
            now_s=now,
            limits=self.limits,
            target=latest.local.target if latest else None,
            obstacles=latest.local.obstacles if latest else None,
            pose=self.odometry.pose if self.odometry else None,
            measured_linear_mps=self.odometry.linear_mps if self.odometry else None,
            last_seen=self.memory.last,
            estimate=estimate,
            manual=self.manual,
            safety=self.safety,
            extras={key: source() for key, source in self.context_sources.items()},
        )

    async def _tick(self, now: float, periodic: bool) -> None:
        assert self.machine is not None
        base = self.driver.base
        self.odometry = await base.read_odometry()
        slot = self.vision.perceptions if self.vision is not None else None
        fresh = slot.take() if slot is not None and slot.fresh else None
        if fresh is not None:
            self.latest = fresh
            self.memory.observe(fresh.local.target, self.odometry.pose)
        if self.sensing is not None and self.vision is not None:
            self.sensing.watch_vision(self.vision.busy_for_s(now), fresh is not None, self.options.vision_stall_s)
        mode = self.machine.mode
        step = self.machine.behavior.step(self.context(now))
        if step.request is not None and step.request.mode != mode:
            self.machine.request(step.request.mode, f"event: {step.request.cause}", source=mode)
        command = step.command
        if not command.is_finite():
            self.counters.nonfinite_commands += 1
            command = STOP
        # "stopped" stops at once as well: it is what the operator's `qbotd mode stop` asks for,
        # and a stop ramped down at the acceleration limit still drives 0.6 s from 0.3 m/s.
        hard_stop = mode in (STARTUP, FAULT, "stopped") or (self.safety.triggered and mode != "manual")
        limited = limit_command(STOP if hard_stop else command, self.limits)
        if hard_stop:
            await base.stop()  # at once, not ramped down at the acceleration limit
        else:
            await base.set_velocity(limited.command.linear_mps, limited.command.angular_radps)
        sent = asyncio.get_running_loop().time()
        self.last_command = limited.command
        self.last_wheels = (limited.left_mps, limited.right_mps)
        if fresh is not None:
            self.loop.stats.latencies_s.append(sent - fresh.arrival_s)
        self.sink.record(
            tm.topic(self.robot_id, tm.WHEEL_COMMAND),
            sent,
            {
                "linear_mps": limited.command.linear_mps,
                "angular_radps": limited.command.angular_radps,
                "left_mps": limited.left_mps,
                "right_mps": limited.right_mps,
                "saturated": limited.saturated,
            },
        )
        for listener in self.on_tick:
            listener(sent)

    # -- status ---------------------------------------------------------------------------------

    async def _status_task(self) -> None:
        loop = asyncio.get_running_loop()
        base = self.driver.base
        next_battery = loop.time()
        while True:
            await asyncio.sleep(self.options.status_period_s)
            now = loop.time()
            if now >= next_battery:
                next_battery = now + self.options.battery_period_s
                self.battery = await base.read_battery()
                self.safety_monitor.poll(await base.read_safety())
            if self.odometry is not None:
                pose = self.odometry.pose
                self.sink.record(
                    tm.topic(self.robot_id, tm.POSE),
                    now,
                    {**pose.as_dict(), "frame_id": self.odometry.frame_id},
                )

    def status(self) -> dict[str, Any]:
        """The ``status`` reply (see docs/daemon.md for the fields)."""
        return build_status(self)

    def snapshot(self) -> DaemonSnapshot:
        """The daemon's state now, read-only (what a component may see)."""
        latest = self.latest
        return DaemonSnapshot(
            self.robot_id, self.mode, self.ready, self.odometry,
            latest.perception if latest is not None else None, self.safety,
        )

    def _set_manual(self, command: ManualCommand) -> None:
        self.manual = command

    # -- fault injection (tests, bring-up) ------------------------------------------------------

    def inject_control_stall(self, duration_s: float) -> None:
        """Hold the control loop for ``duration_s`` (the base's own watchdog must stop the wheels)."""
        self.loop.stall(duration_s)


class _Host:
    """The :class:`~qbotd.daemon.extension.ComponentHost` a component receives: the daemon's
    extension points and a read-only snapshot, not the daemon."""

    def __init__(self, daemon: Daemon) -> None:
        self._daemon = daemon

    @property
    def robot_id(self) -> str:
        return self._daemon.robot_id

    @property
    def driver_clock(self) -> Callable[[], float] | None:
        clock = getattr(self._daemon.driver, "clock", None)
        return clock if callable(clock) else None

    def add_status_section(self, key: str, provider: Callable[[], Any]) -> None:
        self._daemon.status_sections[key] = provider

    def add_command(self, name: str, handler: Handler) -> None:
        self._daemon.socket_commands[name] = handler

    def add_context_source(self, key: str, source: Callable[[], object]) -> None:
        self._daemon.context_sources[key] = source

    def set_estimate_source(self, source: Callable[[], EstimateView | None]) -> None:
        self._daemon.estimate_source = source

    def on_tick(self, callback: Callable[[float], object]) -> None:
        self._daemon.on_tick.append(callback)

    def on_mode(self, callback: Callable[[str, str, str], object]) -> None:
        self._daemon.on_mode.append(callback)

    def on_ready(self, callback: Callable[[str], object]) -> None:
        self._daemon.on_ready.append(callback)

    def check_mode(self, mode: str) -> str | None:
        return self._daemon.check_mode(mode)

    def request_mode(self, mode: str, cause: str) -> str:
        return self._daemon.request_mode(mode, cause)

    def snapshot(self) -> DaemonSnapshot:
        return self._daemon.snapshot()
