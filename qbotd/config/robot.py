"""The ``robot.toml`` schema: everything one robot's daemon needs."""

from __future__ import annotations

import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec

from qbotd.behaviors.settings import ControlSettings
from qbotd.camera_model import CameraIntrinsics, CameraMount
from qbotd.config import defaults
from qbotd.config.loader import ConfigError, flatten, load_struct, read_toml
from qbotd.drivers.contracts import DriverLimits
from qbotd.perception.settings import VisionSettings

Positive = Annotated[float, msgspec.Meta(gt=0.0)]
ROBOT_ID_PATTERN = r"^[a-z][a-z0-9_-]{0,31}$"
"""A robot id (config, mesh messages, key files): a lower-case letter, then up to 31 of ``a-z0-9_-``."""
RobotId = Annotated[str, msgspec.Meta(pattern=ROBOT_ID_PATTERN)]


class _Table(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """Base for config tables: immutable, keyword-only, unknown keys rejected."""


class RobotSection(_Table, frozen=True, forbid_unknown_fields=True, kw_only=True):
    id: RobotId = "qbot1"
    driver: Annotated[str, msgspec.Meta(min_length=1)] = "fake"
    log_level: Literal["debug", "info", "warning", "error"] = "info"
    socket_path: str = ""
    """Control socket; "" = ``$QBOTD_RUNTIME_DIR`` or ``$RUNTIME_DIRECTORY`` or /tmp, + ``qbotd-<id>.sock``."""


class LimitsSection(_Table, frozen=True, forbid_unknown_fields=True, kw_only=True):
    max_wheel_speed_mps: Annotated[float, msgspec.Meta(gt=0.0, le=0.7)] = 0.7
    wheel_base_m: Annotated[float, msgspec.Meta(gt=0.1, lt=0.5)] = 0.235
    wheel_radius_m: Annotated[float, msgspec.Meta(gt=0.0, lt=0.2)] = 0.035
    robot_radius_m: Annotated[float, msgspec.Meta(gt=0.0, lt=1.0)] = 0.175
    max_angular_speed_radps: Annotated[float, msgspec.Meta(gt=0.0, le=math.pi)] = math.pi
    max_linear_accel_mps2: Annotated[float, msgspec.Meta(gt=0.0, le=5.0)] = 0.5
    max_angular_accel_radps2: Annotated[float, msgspec.Meta(gt=0.0, le=20.0)] = 3.5
    command_timeout_s: Annotated[float, msgspec.Meta(gt=0.0, le=2.0)] = 0.2

    def to_limits(self) -> DriverLimits:
        return DriverLimits(**msgspec.structs.asdict(self))


class CameraSection(_Table, frozen=True, forbid_unknown_fields=True, kw_only=True):
    kind: Literal["fake", "kinect", "none"] = "fake"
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


class FakeSection(_Table, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """The fake driver: which world, which robot in it, how noisy."""

    scenario: str = ""
    """Scenario TOML for an in-process world; "" = the default demo scenario."""
    world_endpoint: str = ""
    """``tcp://host:port`` of a ``qbotd world`` server; "" = run the world in-process."""
    name: str = ""
    """This robot's name in the scenario; "" = the robot id."""
    seed: Annotated[int, msgspec.Meta(ge=0)] = 0


class SerialSection(_Table, frozen=True, forbid_unknown_fields=True, kw_only=True):
    device: str = ""
    """"" = ``/dev/kobuki``, else the first ``/dev/ttyUSB*``."""
    baud: Literal[115200] = 115200
    link_timeout_s: Annotated[float, msgspec.Meta(ge=0.04, le=1.0)] = 0.1
    """No valid feedback packet for this long = link lost (the Kobuki streams one every 20 ms)."""
    guard: bool = True
    """Run the base guard process, which stops the base when the daemon stops beating."""
    guard_timeout_s: Annotated[float, msgspec.Meta(ge=0.05, le=0.5)] = 0.15
    """The guard stops the base after this long without a heartbeat (the daemon beats at 50 Hz)."""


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
    limits: LimitsSection = msgspec.field(default_factory=LimitsSection)
    camera: CameraSection = msgspec.field(default_factory=CameraSection)
    vision: VisionSettings = msgspec.field(default_factory=VisionSettings)
    control: ControlSettings = msgspec.field(default_factory=ControlSettings)
    modes: ModesSection = msgspec.field(default_factory=ModesSection)
    fake: FakeSection = msgspec.field(default_factory=FakeSection)
    serial: SerialSection = msgspec.field(default_factory=SerialSection)
    start_pose: StartPose = msgspec.field(default_factory=StartPose)
    signals: SignalsSection = msgspec.field(default_factory=SignalsSection)
    battery: BatterySection = msgspec.field(default_factory=BatterySection)
    calibration: CalibrationSection = msgspec.field(default_factory=CalibrationSection)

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


DEFAULT_CONFIG_DIR = defaults.packaged_dir()
"""The packaged defaults (``config/`` of the repository; see :mod:`qbotd.config.defaults`)."""


def default_robot_config_path() -> Path:
    """``$QBOTD_CONFIG``, ``/etc/qbotd/robot.toml`` or the packaged ``robot.toml``, in that order."""
    return defaults.robot_config_path()


def load_robot_config(
    path: Path | str | None = None, overrides: Iterable[tuple[str, Any]] = ()
) -> RobotConfig:
    """Load and validate a robot config; ``None`` means :func:`default_robot_config_path`."""
    path = Path(path) if path is not None else default_robot_config_path()
    saved = override_path(path)
    if saved.is_file():
        # The override file is checked on its own first, so a bad saved value names that file.
        load_struct(saved, RobotConfig)
        pairs = list(flatten(read_toml(saved)).items())
        source = f"{path} (+ {saved.name})"
        config = load_struct(path, RobotConfig, [*pairs, *overrides], source=source)
        return config.check(source)
    return load_struct(path, RobotConfig, overrides).check(str(path))

