"""Startup (seed §4.3): the self-diagnostics that must pass before the robot moves, and the mode
it then enters.

The checks read the battery and the safety sensors, build the vision pipeline (calibration files
included) on the vision thread, and measure the camera's frame rate; any failure is a reason
string and the daemon enters ``fault`` (``startup: <reason>``), which only a restart lifts.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Collection

from qbotd.config.robot import ModesSection, RobotConfig
from qbotd.core.errors import ConfigError
from qbotd.core.robot import BatteryState, DriverLimits, SafetyState
from qbotd.daemon.capture import CameraCapture
from qbotd.daemon.machine import FAULT
from qbotd.daemon.safety import SAFE_MODES, safety_mode
from qbotd.daemon.vision_task import PerceptionPipeline, VisionWorker
from qbotd.drivers.contracts import Base, Camera


async def startup_checks(
    base: Base,
    modes: ModesSection,
    capture: CameraCapture | None,
    vision: VisionWorker | None,
    *,
    build_pipeline: Callable[[], PerceptionPipeline],
    rate_window_s: float,
    readings: Callable[[BatteryState, SafetyState], None],
) -> str | None:
    """Self-diagnostics; ``None`` = pass, else the reason.  ``readings`` gets the first battery and
    safety readings the moment they are taken (the daemon shows them while the checks go on)."""
    loop = asyncio.get_running_loop()
    try:
        battery = await base.read_battery()
        safety = await base.read_safety()
    except Exception as exc:
        return f"base does not answer: {exc!r}"
    readings(battery, safety)
    if battery.percent < modes.min_battery_percent:
        return f"battery {battery.percent:.0f}% < {modes.min_battery_percent:.0f}%"
    if safety.triggered:
        return f"safety sensor active: {', '.join(safety.active())}"
    if capture is None or vision is None:
        return None
    try:
        if vision.pipeline is None:
            vision.pipeline = await vision.call(build_pipeline)
    except (ConfigError, OSError, ValueError) as exc:
        return f"calibration/vision setup failed: {exc}"
    deadline = loop.time() + modes.startup_frame_timeout_s
    while capture.received == 0 or vision.processed == 0:
        if loop.time() >= deadline:
            if capture.received == 0:
                repeated = f" ({capture.repeated} repeated frames dropped)" if capture.repeated else ""
                return f"camera delivered no frame within {modes.startup_frame_timeout_s:g} s{repeated}"
            return (
                f"camera delivered no valid frame within {modes.startup_frame_timeout_s:g} s "
                f"({vision.frame_errors} rejected; last: {vision.last_frame_error})"
            )
        await asyncio.sleep(0.01)
    first, t0 = capture.received, loop.time()
    await asyncio.sleep(rate_window_s)
    rate = (capture.received - first) / (loop.time() - t0)
    if rate < modes.min_frame_rate_hz:
        return f"camera frame rate {rate:.1f} Hz < {modes.min_frame_rate_hz:g} Hz"
    return None


def build_pipeline(config: RobotConfig, camera: Camera | None, limits: DriverLimits) -> PerceptionPipeline:
    """The vision pipeline for this robot's camera (run on the vision thread: it reads files)."""
    from qbotd.perception.pipeline import VisionPipeline

    intrinsics = camera.intrinsics if camera is not None else config.camera.intrinsics()
    return VisionPipeline(config.vision, intrinsics, config.camera.mount(), robot_radius_m=limits.robot_radius_m)


def first_mode(
    initial: str, available: Collection[str], safety: SafetyState, camera_stalled: bool
) -> tuple[str, str, bool]:
    """The mode entered once the checks passed, its cause, and whether ``initial`` was unavailable.

    A sensor that went active after the checks holds the robot still (``stopped`` or ``fault``, as
    a safety event would); a camera stall reported during startup faults instead of searching blind
    (with the stall's own cause, so frames resuming lift it).
    """
    unavailable = initial not in available
    if unavailable:
        initial = "stopped"
    if safety.triggered and initial not in SAFE_MODES:
        initial = safety_mode(safety.active())
    cause = "startup passed" if initial != FAULT else f"safety: {', '.join(safety.active())}"
    if camera_stalled and initial not in (FAULT, "stopped", "manual"):
        initial, cause = FAULT, "fault: camera stalled during startup"
    return initial, cause, unavailable
