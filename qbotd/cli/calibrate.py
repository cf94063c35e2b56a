"""``qbotd calibrate gyro|wheelbase|camera``: measure the robot's constants instead of trusting them.

Each command opens the robot's driver itself (the daemon must not be running: it holds the serial
port), measures, prints the configured and the measured value, and writes the measured one to the
override file beside the config (``robot.overrides.toml``, read at the next start) only with
``--write``:

- ``gyro``: the gyro's rate while the robot stands still for ``--duration`` s (a robot that moves —
  wheels turning, heading wobbling — is refused) → ``calibration.gyro_bias_dps``, which the
  odometry subtracts from every gyro step.
- ``wheelbase``: spins in place ``--turns`` turns and compares the gyro's turn (bias removed) with
  the encoders' wheel-travel difference → ``limits.wheel_base_m``.  It needs a clear circle of the
  robot's diameter; a bumper or cliff stops it at once.
- ``camera``: fits the floor plane in ``--frames`` depth images (RANSAC) → ``camera.height_m`` and
  ``camera.tilt_deg``.  The floor must fill a good part of the lower image.
"""

from __future__ import annotations

import argparse
import asyncio
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from qbotd.cli.common import CliError, add_config_options, positive_float, print_json, robot_config_from_args

SAMPLE_PERIOD_S = 0.02
COMMAND_PERIOD_S = 0.05


@dataclass(frozen=True, slots=True)
class Measured:
    """One calibration's result: ``values`` are config keys → (configured, measured)."""

    what: str
    values: dict[str, tuple[float, float]]
    detail: dict[str, float]


def register(sub: Any) -> None:
    p = sub.add_parser("calibrate", help="measure gyro bias, wheel base or camera mount; --write saves them")
    p.add_argument("what", choices=["gyro", "wheelbase", "camera"])
    p.add_argument("--write", action="store_true", help="save the measured values to the override file beside the config")
    p.add_argument("--duration", type=positive_float, default=5.0, metavar="S", help="gyro: how long to stand still (default 5 s)")
    p.add_argument("--turns", type=positive_float, default=3.0, metavar="N", help="wheelbase: turns to spin (default 3)")
    p.add_argument("--rate", type=positive_float, default=1.5, metavar="RAD_S", help="wheelbase: spin rate (default 1.5 rad/s)")
    p.add_argument("--frames", type=int, default=5, metavar="N", help="camera: depth frames to fit (default 5)")
    p.add_argument("--robot-id", help="override robot.id")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_config_options(p)
    p.set_defaults(handler=calibrate_command)


async def _samples(base: Any, duration_s: float) -> list[Any]:
    loop = asyncio.get_running_loop()
    end = loop.time() + duration_s
    out = [await base.read_inertial()]
    while loop.time() < end:
        await asyncio.sleep(SAMPLE_PERIOD_S)
        out.append(await base.read_inertial())
    return out


def _inertial_base(driver: Any) -> Any:
    from qbotd.drivers.contracts import InertialSensors

    base = driver.base
    if not isinstance(base, InertialSensors):
        raise CliError(f"driver {driver.name}: its base gives no raw gyro/encoder readings")
    return base


async def measure_gyro_bias(driver: Any, config: Any, duration_s: float) -> Measured:
    """Stand still (wheels commanded to zero) and measure the gyro's rate."""
    from qbotd.estimation.calibration import gyro_bias

    base = _inertial_base(driver)
    await base.stop()
    await asyncio.sleep(0.3)  # let a base that was moving come to rest
    result = gyro_bias(await _samples(base, duration_s))
    new = round(math.degrees(result.bias_radps), 5)
    return Measured("gyro", {"calibration.gyro_bias_dps": (config.calibration.gyro_bias_dps, new)},
                    {"duration_s": result.duration_s, "samples": result.samples})


async def measure_wheel_base(driver: Any, config: Any, turns: float, rate_radps: float) -> Measured:
    """Spin in place ``turns`` turns (by the gyro) and compare with the encoders."""
    from qbotd.estimation.calibration import CalibrationRefused, wheel_base

    base = _inertial_base(driver)
    bias = math.radians(config.calibration.gyro_bias_dps)
    await base.stop()
    await asyncio.sleep(0.3)
    start = await base.read_inertial()
    goal = 2.0 * math.pi * turns
    loop = asyncio.get_running_loop()
    deadline = loop.time() + goal / rate_radps * 2.0 + 5.0
    try:
        while True:
            now = await base.read_inertial()
            turned = now.gyro_heading_rad - start.gyro_heading_rad - bias * (now.stamp_s - start.stamp_s)
            if turned >= goal:
                break
            safety = await base.read_safety()
            if safety.triggered:
                raise CalibrationRefused(f"stopped: {', '.join(safety.active())} (it needs a clear circle of {2 * config.limits.robot_radius_m:.2f} m)")
            if loop.time() > deadline:
                raise CalibrationRefused(f"turned only {math.degrees(turned):.0f} of {math.degrees(goal):.0f} deg in time (wheels slipping?)")
            slow = min(1.0, max(0.2, (goal - turned) / 0.5))  # ease into the last half radian
            await base.set_velocity(0.0, rate_radps * slow)
            await asyncio.sleep(COMMAND_PERIOD_S)
    finally:
        await base.stop()
    await asyncio.sleep(0.5)  # braked: the last of the turn is counted by both sensors
    result = wheel_base(start, await base.read_inertial(), bias)
    new = round(result.wheel_base_m, 5)
    return Measured("wheelbase", {"limits.wheel_base_m": (config.limits.wheel_base_m, new)},
                    {"gyro_turn_deg": math.degrees(result.gyro_turn_rad), "encoder_difference_m": result.encoder_difference_m})


async def measure_camera(driver: Any, config: Any, frames: int) -> Measured:
    """Fit the floor in ``frames`` depth images; the mean height and tilt."""
    from qbotd.perception.floor import fit_floor

    camera = driver.camera
    if camera is None:
        raise CliError("camera calibration needs a camera (camera.kind is none)")
    await driver.base.stop()
    fits = []
    for k in range(frames):
        frame = await camera.read_frame()
        fits.append(await asyncio.to_thread(fit_floor, frame.depth_mm, frame.intrinsics, config.camera.mount(), seed=k))
    height = sum(f.height_m for f in fits) / len(fits)
    tilt = math.degrees(sum(f.tilt_rad for f in fits) / len(fits))
    spread = max(abs(math.degrees(f.tilt_rad) - tilt) for f in fits)
    return Measured(
        "camera",
        {"camera.height_m": (config.camera.height_m, round(height, 4)), "camera.tilt_deg": (config.camera.tilt_deg, round(tilt, 3))},
        {"frames": len(fits), "inliers_min": min(f.inliers for f in fits), "rms_mm": 1000 * max(f.rms_m for f in fits),
         "tilt_spread_deg": spread},
    )


async def _run(args: argparse.Namespace, config: Any) -> Measured:
    from qbotd.drivers.registry import DriverRegistryError, create_driver

    try:
        driver = create_driver(config)
    except DriverRegistryError as exc:
        raise CliError(str(exc), exit_code=2) from None
    await driver.start()
    try:
        if args.what == "gyro":
            return await measure_gyro_bias(driver, config, args.duration)
        if args.what == "wheelbase":
            return await measure_wheel_base(driver, config, args.turns, args.rate)
        return await measure_camera(driver, config, args.frames)
    finally:
        await driver.close()


def config_path(args: argparse.Namespace) -> Path:
    from qbotd.core.defaults import packaged_dir
    from qbotd.config.robot import default_robot_config_path

    path = Path(args.config) if args.config else default_robot_config_path()
    if path.resolve().parent == packaged_dir().resolve():
        raise CliError("--write: this is the packaged default config; give --config FILE (qbotd config init DIR writes one)", exit_code=2)
    return path


def calibrate_command(args: argparse.Namespace) -> int:
    import sys

    from qbotd.config.robot import override_path
    from qbotd.daemon.params import Change, persist
    from qbotd.estimation.calibration import CalibrationRefused
    from qbotd.core.logsetup import configure
    from qbotd.perception.floor import FloorNotFound

    target = config_path(args) if args.write else None  # refuse before the robot moves
    config = robot_config_from_args(args, [("robot.id", args.robot_id)] if args.robot_id else [])
    configure(config.robot.id, "warning", stream=sys.stderr)
    try:
        measured = asyncio.run(_run(args, config))
    except (CalibrationRefused, FloorNotFound) as exc:
        raise CliError(f"calibrate {args.what}: {exc}") from None
    written = ""
    if target is not None:
        written = str(persist(override_path(target), [Change(k, old, new) for k, (old, new) in measured.values.items()]))
    if args.json:
        print_json({"what": measured.what, "values": {k: {"configured": o, "measured": n} for k, (o, n) in measured.values.items()},
                    "detail": measured.detail, "written": written})
    else:
        for key, (old, new) in measured.values.items():
            print(f"{key}: configured {old:g}, measured {new:g}")
        print(", ".join(f"{k} {v:.4g}" for k, v in measured.detail.items()))
        print(f"saved to {written}" if written else "not saved (--write saves it)")
    return 0
