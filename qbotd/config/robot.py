"""The ``robot.toml`` schema: everything one robot's daemon needs."""

from __future__ import annotations

import math
import os
from collections.abc import Iterable
from importlib.metadata import entry_points
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

import msgspec

from qbotd.behaviors.settings import ControlSettings
from qbotd.core import defaults
from qbotd.core.camera import CameraIntrinsics, CameraMount
from qbotd.core.errors import ConfigError
from qbotd.core.robot import DriverLimits, RobotId
from qbotd.core.toml import apply_overrides, flatten, read_toml, validate
from qbotd.perception.settings import VisionSettings

Positive = Annotated[float, msgspec.Meta(gt=0.0)]
S = TypeVar("S")


class _Table(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """Base for config tables: immutable, keyword-only, unknown keys rejected."""


class RobotSection(_Table, frozen=True, forbid_unknown_fields=True, kw_only=True):
    id: RobotId = "qbot1"
    driver: Annotated[str, msgspec.Meta(min_length=1)] = "fake"
    log_level: Literal["debug", "info", "warning", "error"] = "info"
    socket_path: str = ""
    """Control socket; "" = ``$QBOTD_RUNTIME_DIR`` or ``$RUNTIME_DIRECTORY`` or /tmp, + ``qbotd-<id>.sock``."""


DRIVER_GROUP = "qbotd.drivers"
"""The entry-point group drivers register in (``qbotd.drivers.registry`` loads them)."""


def installed_driver_names() -> frozenset[str]:
    """Every installed driver's name: each may bring its own ``[<name>]`` table."""
    return frozenset(ep.name for ep in entry_points(group=DRIVER_GROUP))


class CameraSection(_Table, frozen=True, forbid_unknown_fields=True, kw_only=True):
    kind: Annotated[str, msgspec.Meta(pattern=r"^[a-z][a-z0-9_-]{0,31}$")] = "fake"
    """"none", or a camera the driver knows (the fake driver: "fake"; the QBot2: "kinect")."""
    device_index: Annotated[int, msgspec.Meta(ge=0)] = 0
    width_px: Annotated[int, msgspec.Meta(ge=16, le=4096)] = 640
    height_px: Annotated[int, msgspec.Meta(ge=16, le=4096)] = 480
    fx_px: Positive = 525.0
    fy_px: Positive = 525.0
    cx_px: float = 319.5
    cy_px: float = 239.5
    height_m: Annotated[float, msgspec.Meta(gt=0.0, lt=2.0)] = 0.30
    forward_m: Annotated[float, msgspec.Meta(ge=-0.5, le=0.5)] = 0.10
    tilt_deg: Annotated[float, msgspec.Meta(ge=-45.0, le=45.0)] = 0.0
    rate_hz: Annotated[float, msgspec.Meta(ge=1.0, le=60.0)] = 30.0
    """Frames per second the camera is run at; the stall timeout is never less than two periods,
    so the lower bound keeps that at most 2 s."""
    frame_timeout_s: Annotated[float, msgspec.Meta(gt=0.0, le=2.0)] = 0.5
    """No frame for this long is a camera fault (at 0.7 m/s, 2 s is 1.4 m driven blind: the bound)."""
    max_invalid_frames: Annotated[int, msgspec.Meta(ge=1, le=90)] = 8
    """This many frames in a row rejected by vision (wrong size, type, …), or repeating the last
    frame's seq/stamp, is a camera fault, as if no frame came (8 = 0.27 s at 30 Hz)."""

    def intrinsics(self) -> CameraIntrinsics:
        return CameraIntrinsics(
            self.width_px, self.height_px, self.fx_px, self.fy_px, self.cx_px, self.cy_px
        )

    def mount(self) -> CameraMount:
        return CameraMount(self.height_m, self.forward_m, math.radians(self.tilt_deg))


class ModesSection(_Table, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """Mode-machine timing (seed §4.3), seconds on the event loop's clock."""

    detection_timeout_s: Annotated[float, msgspec.Meta(gt=0.0, le=600.0)] = 60.0
    target_lost_s: Annotated[float, msgspec.Meta(gt=0.0, le=10.0)] = 2.0
    manual_command_expiry_s: Annotated[float, msgspec.Meta(gt=0.0, le=2.0)] = 0.5
    """The manual dead-man: a drive command is obeyed for this long (bounded: it is a safety stop)."""
    startup_frame_timeout_s: Annotated[float, msgspec.Meta(gt=0.0, le=60.0)] = 5.0
    min_frame_rate_hz: Annotated[float, msgspec.Meta(ge=0.0, le=60.0)] = 5.0
    min_battery_percent: Annotated[float, msgspec.Meta(ge=0.0, le=100.0)] = 10.0
    initial_mode: Literal["detection", "stopped", "manual"] = "detection"


class StartPose(_Table, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """Where the robot starts in the shared world frame (hardware has no global localization)."""

    x_m: float = 0.0
    y_m: float = 0.0
    theta_deg: Annotated[float, msgspec.Meta(ge=-360.0, le=360.0)] = 0.0


LedColor = Literal["off", "green", "red", "orange"]
"""A Kobuki LED's colour (orange = red and green together)."""
SoundName = Literal["", "on", "off", "recharge", "button", "error", "cleaning_start", "cleaning_end"]
"""A Kobuki built-in sound sequence ("" = none)."""


class ModeSignal(_Table, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """How one mode shows on the robot: LED1, LED2 and the sound played on entering it."""

    led1: LedColor = "off"
    led2: LedColor = "off"
    blink: bool = False
    sound: SoundName = ""


def _default_mode_signals() -> dict[str, ModeSignal]:
    return {
        "startup": ModeSignal(led1="orange", led2="off"),
        "detection": ModeSignal(led1="green", led2="orange"),
        "follow": ModeSignal(led1="green", led2="green", sound="button"),
        "recalibration": ModeSignal(led1="orange", led2="orange", sound="cleaning_start"),
        "manual": ModeSignal(led1="orange", led2="off", sound="button"),
        "stopped": ModeSignal(led1="green", led2="off"),
        "fault": ModeSignal(led1="red", led2="red", blink=True, sound="error"),
        "encircle": ModeSignal(led1="green", led2="red"),
        "formation": ModeSignal(led1="red", led2="green"),
        "docking": ModeSignal(led1="orange", led2="green", sound="recharge"),
        "low_battery": ModeSignal(led1="red", led2="off", blink=True, sound="recharge"),
    }


class SignalsSection(_Table, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """The robot shows its mode on the Kobuki's LED1/LED2 and plays a sound on changes."""

    enabled: bool = True
    muted: bool = False
    blink_period_s: Annotated[float, msgspec.Meta(ge=0.1, le=5.0)] = 0.5
    modes: dict[str, ModeSignal] = msgspec.field(default_factory=_default_mode_signals)
    """Per mode (a mode not listed keeps both LEDs off); merged over the defaults."""

    def for_mode(self, mode: str) -> ModeSignal:
        return self.modes.get(mode) or _default_mode_signals().get(mode) or ModeSignal()


class BatterySection(_Table, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """What the daemon does as the battery empties (percent as ``BatteryState.percent``)."""

    low_percent: Annotated[float, msgspec.Meta(ge=0.0, le=100.0)] = 20.0
    """At or below: finish safely — stop and hold, leave the formation, say why."""
    critical_percent: Annotated[float, msgspec.Meta(ge=0.0, le=100.0)] = 8.0
    """At or below: stopped, whatever the mode (only manual stays allowed, to carry it away)."""
    hysteresis_percent: Annotated[float, msgspec.Meta(ge=0.0, le=20.0)] = 3.0
    """The low state clears only above ``low_percent`` + this (or while charging)."""
    auto_dock: bool = False
    """At low battery, drive onto the docking station instead of holding still."""


class CalibrationSection(_Table, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """Measured constants (``qbotd calibrate … --write`` puts them here)."""

    gyro_bias_dps: Annotated[float, msgspec.Meta(ge=-10.0, le=10.0)] = 0.0
    """The gyro's rate while still, °/s; odometry subtracts it from every gyro step."""


class RobotConfig(_Table, frozen=True, forbid_unknown_fields=True, kw_only=True):
    robot: RobotSection = msgspec.field(default_factory=RobotSection)
    limits: DriverLimits = msgspec.field(default_factory=DriverLimits)
    camera: CameraSection = msgspec.field(default_factory=CameraSection)
    vision: VisionSettings = msgspec.field(default_factory=VisionSettings)
    control: ControlSettings = msgspec.field(default_factory=ControlSettings)
    modes: ModesSection = msgspec.field(default_factory=ModesSection)
    start_pose: StartPose = msgspec.field(default_factory=StartPose)
    signals: SignalsSection = msgspec.field(default_factory=SignalsSection)
    battery: BatterySection = msgspec.field(default_factory=BatterySection)
    calibration: CalibrationSection = msgspec.field(default_factory=CalibrationSection)
    drivers: dict[str, dict[str, Any]] = msgspec.field(default_factory=dict)
    """The drivers' own tables (``[fake]``, ``[qbot2]``, a plug-in's ``[<name>]``), as read: each
    driver validates its own with :meth:`driver_settings`.  Assembled by the loader, not a key."""
    source: str = ""
    """Where this config came from (errors name it).  Set by the loader, not a key."""

    def driver_settings(self, name: str, kind: type[S]) -> S:
        """The ``[name]`` table validated into the driver's own struct ``kind`` (its defaults
        when the file has no such table); errors are ``ConfigError``s located like the file's."""
        return validate(self.drivers.get(name, {}), kind, self.source or "robot config", prefix=f"{name}.")

    def socket_path(self) -> Path:
        """The control socket's path (one per robot id, so daemons can run side by side)."""
        if self.robot.socket_path:
            return Path(self.robot.socket_path)
        base = os.environ.get("QBOTD_RUNTIME_DIR") or os.environ.get("RUNTIME_DIRECTORY") or "/tmp"
        return Path(base) / f"qbotd-{self.robot.id}.sock"

    def check(self, source: str) -> RobotConfig:
        """Cross-field checks msgspec cannot express; returns self."""
        if self.control.max_linear_mps > self.limits.max_wheel_speed_mps:
            raise ConfigError(
                f"{source}: control.max_linear_mps: expected <= limits.max_wheel_speed_mps "
                f"({self.limits.max_wheel_speed_mps}), got {self.control.max_linear_mps}"
            )
        if self.control.obstacle_stop_m > self.control.obstacle_slow_m:
            raise ConfigError(
                f"{source}: control.obstacle_stop_m: expected <= control.obstacle_slow_m, "
                f"got {self.control.obstacle_stop_m} > {self.control.obstacle_slow_m}"
            )
        if self.battery.critical_percent > self.battery.low_percent:
            raise ConfigError(
                f"{source}: battery.critical_percent: expected <= battery.low_percent, "
                f"got {self.battery.critical_percent} > {self.battery.low_percent}"
            )
        return self


def override_path(config_path: Path) -> Path:
    """The override file beside ``config_path`` (``robot.toml`` → ``robot.overrides.toml``), written
    by ``qbotd param set --persist`` and ``qbotd calibrate … --write``."""
    return config_path.with_name(f"{config_path.stem}.overrides.toml")


def default_robot_config_path() -> Path:
    """``$QBOTD_CONFIG``, ``/etc/qbotd/robot.toml`` or the packaged ``robot.toml``, in that order."""
    return defaults.robot_config_path()


ASSEMBLED = ("drivers", "source")
"""RobotConfig fields the loader fills in; a file or an override may not set them."""


def _load(path: Path, overrides: Iterable[tuple[str, Any]], source: str) -> RobotConfig:
    """Read, override, set the installed drivers' own tables aside, validate the rest."""
    data = apply_overrides(read_toml(path), overrides)
    for key in ASSEMBLED:
        if key in data:
            raise ConfigError(f"{source}: {key}: unknown key (check the spelling; see config/ for the keys this version knows)")
    tables = {name: data.pop(name) for name in sorted(installed_driver_names()) if isinstance(data.get(name), dict)}
    config = validate(data, RobotConfig, source)
    return msgspec.structs.replace(config, drivers=tables, source=source)


def load_robot_config(
    path: Path | str | None = None, overrides: Iterable[tuple[str, Any]] = ()
) -> RobotConfig:
    """Load and validate a robot config; ``None`` means :func:`default_robot_config_path`.

    A top-level table named after an installed driver (``[fake]``, ``[qbot2]``, a plug-in's) is
    that driver's: it is kept as read in ``drivers`` and validated by the driver itself
    (:meth:`RobotConfig.driver_settings`); any other unknown key is an error here."""
    path = Path(path) if path is not None else default_robot_config_path()
    saved = override_path(path)
    if saved.is_file():
        # The override file is checked on its own first, so a bad saved value names that file.
        _load(saved, (), str(saved))
        pairs = list(flatten(read_toml(saved)).items())
        source = f"{path} (+ {saved.name})"
        return _load(path, [*pairs, *overrides], source).check(source)
    return _load(path, overrides, str(path)).check(str(path))

