"""A driver conformance check: does a driver keep the contract the daemon relies on?

For authors of drivers (qbotd's own and third-party ones)::

    import asyncio
    from qbotd.config.robot import load_robot_config
    from qbotd.testing.conformance import check_driver

    report = asyncio.run(check_driver(MyBotDriver(load_robot_config("robot.toml"))))

It starts the driver, exercises the base (limits, velocity and wheel commands, stop, odometry,
safety, battery, the safety listener, ``info``), the camera if there is one (two frames: registered
RGB-D of the advertised size, never the same frame twice), the driver's clock, and closes it twice.
A broken promise raises :class:`ConformanceError` naming it; the report lists what was checked.
Run it on the hardware edge the driver is for (a real device, a pseudo-terminal, a fake world):
it moves the wheels at 0.05 m/s for a moment.
"""

from __future__ import annotations

import asyncio
import json
import math
from dataclasses import dataclass, field

import msgspec
import numpy as np

from qbotd.core.errors import QbotdError
from qbotd.core.robot import BatteryState, DriverLimits, Odometry, RgbdFrame, SafetyState
from qbotd.drivers.contracts import Base, Camera, Driver


class ConformanceError(QbotdError, AssertionError):
    """The driver broke a promise of the driver contract (the message says which)."""


@dataclass(slots=True)
class ConformanceReport:
    """What :func:`check_driver` verified, in order."""

    driver: str
    checks: list[str] = field(default_factory=list)
    camera: bool = False

    def passed(self, what: str) -> None:
        self.checks.append(what)


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ConformanceError(message)


async def _timed(what: str, awaitable: object, timeout_s: float) -> object:
    try:
        async with asyncio.timeout(timeout_s):
            return await awaitable  # type: ignore[misc]
    except TimeoutError:
        raise ConformanceError(f"{what} did not return within {timeout_s:g} s") from None


def _check_limits(limits: object) -> None:
    _require(isinstance(limits, DriverLimits), f"base.limits is a {type(limits).__name__}, not a DriverLimits")
    assert isinstance(limits, DriverLimits)
    values = msgspec.structs.asdict(limits)
    bad = {k: v for k, v in values.items() if not (isinstance(v, float) and math.isfinite(v) and v > 0)}
    _require(not bad, f"base.limits must be finite and positive: {bad}")


async def _check_base(base: Base, report: ConformanceReport, timeout_s: float) -> None:
    _require(isinstance(base, Base), "driver.base does not implement the Base protocol")
    _check_limits(base.limits)
    report.passed("base.limits: a DriverLimits, every value finite and positive")
    odom = await _timed("base.read_odometry()", base.read_odometry(), timeout_s)
    _require(isinstance(odom, Odometry), f"read_odometry() returned a {type(odom).__name__}, not Odometry")
    assert isinstance(odom, Odometry)
    pose = odom.pose
    _require(all(math.isfinite(v) for v in (odom.stamp_s, pose.x_m, pose.y_m, pose.theta_rad)),
             f"read_odometry() is not finite: {odom}")
    report.passed("base.read_odometry(): finite pose and stamp")
    safety = await _timed("base.read_safety()", base.read_safety(), timeout_s)
    _require(isinstance(safety, SafetyState), f"read_safety() returned a {type(safety).__name__}, not SafetyState")
    report.passed("base.read_safety(): a SafetyState")
    battery = await _timed("base.read_battery()", base.read_battery(), timeout_s)
    _require(isinstance(battery, BatteryState), f"read_battery() returned a {type(battery).__name__}, not BatteryState")
    assert isinstance(battery, BatteryState)
    _require(math.isfinite(battery.voltage_v) and 0.0 <= battery.percent <= 100.0,
             f"read_battery() out of range: {battery}")
    report.passed("base.read_battery(): finite voltage, percent in [0, 100]")
    seen: list[SafetyState] = []
    base.add_safety_listener(seen.append)
    report.passed("base.add_safety_listener(): accepted")
    await _timed("base.set_velocity()", base.set_velocity(0.05, 0.0), timeout_s)
    await asyncio.sleep(0.1)
    await _timed("base.set_wheel_speeds()", base.set_wheel_speeds(0.0, 0.0), timeout_s)
    await _timed("base.stop()", base.stop(), timeout_s)
    report.passed("base.set_velocity(), set_wheel_speeds(), stop(): accepted")
    try:
        await base.set_velocity(math.nan, 0.0)
    except (ValueError, QbotdError):
        pass  # refusing is allowed; what matters is that the wheels end stopped
    await base.stop()
    report.passed("base.set_velocity(nan, 0): no crash past a stop")
    info = base.info()
    _require(isinstance(info, dict), f"base.info() returned a {type(info).__name__}, not a dict")
    try:
        json.dumps(info, default=str)
    except (TypeError, ValueError) as exc:
        raise ConformanceError(f"base.info() is not JSON-able: {exc}") from None
    report.passed("base.info(): a JSON-able dict")


async def _check_camera(camera: Camera, report: ConformanceReport, timeout_s: float) -> None:
    _require(isinstance(camera, Camera), "driver.camera does not implement the Camera protocol")
    intr = camera.intrinsics
    frames: list[RgbdFrame] = []
    for _ in range(2):
        frame = await _timed("camera.read_frame()", camera.read_frame(), timeout_s)
        _require(isinstance(frame, RgbdFrame), f"read_frame() returned a {type(frame).__name__}, not RgbdFrame")
        assert isinstance(frame, RgbdFrame)
        shape = (intr.height_px, intr.width_px)
        _require(frame.rgb.dtype == np.uint8 and frame.rgb.shape == (*shape, 3),
                 f"frame.rgb is {frame.rgb.dtype} {frame.rgb.shape}, expected uint8 {(*shape, 3)}")
        _require(frame.depth_mm.dtype == np.uint16 and frame.depth_mm.shape == shape,
                 f"frame.depth_mm is {frame.depth_mm.dtype} {frame.depth_mm.shape}, expected uint16 {shape}")
        _require(math.isfinite(frame.stamp_s), f"frame.stamp_s is not finite: {frame.stamp_s}")
        frames.append(frame)
    first, second = frames
    _require(second.seq > first.seq and second.stamp_s >= first.stamp_s,
             f"read_frame() returned a frame already returned (seq {first.seq} → {second.seq}, "
             f"stamp {first.stamp_s} → {second.stamp_s})")
    report.camera = True
    report.passed("camera.read_frame(): registered RGB-D of the advertised size, a new frame each time")


async def check_driver(driver: Driver, *, timeout_s: float = 5.0) -> ConformanceReport:
    """Run ``driver`` through the contract (see the module docstring); closes it at the end."""
    _require(isinstance(driver, Driver), f"{type(driver).__name__} does not implement the Driver protocol")
    _require(isinstance(driver.name, str) and bool(driver.name), f"driver.name must be a non-empty str, got {driver.name!r}")
    report = ConformanceReport(driver.name)
    await _timed("driver.start()", driver.start(), timeout_s)
    report.passed("driver.start()")
    try:
        t0 = driver.clock()
        await asyncio.sleep(0.02)
        t1 = driver.clock()
        _require(math.isfinite(t0) and t1 >= t0, f"driver.clock() must be finite and never go back: {t0} → {t1}")
        report.passed("driver.clock(): finite, monotonic")
        await _check_base(driver.base, report, timeout_s)
        if driver.camera is not None:
            await _check_camera(driver.camera, report, timeout_s)
    finally:
        await _timed("driver.close()", driver.close(), timeout_s)
        await _timed("driver.close() again", driver.close(), timeout_s)
    report.passed("driver.close(): idempotent")
    return report
