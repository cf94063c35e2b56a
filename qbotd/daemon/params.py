"""Live parameters: read and change a running daemon's ``robot.toml`` values without a restart.

A parameter is a config key path (``control.k_v``, ``vision.hsv_lower``, ``camera.tilt_deg``).  A
change is validated exactly as the file is — the whole config is rebuilt from the current values
plus the change and run through the same schema and cross-field checks, so a refusal reads like a
config error (``param: control.k_v: expected a float >= 0.0, got -1.0``) — and then classified:

* **live** keys are applied at the daemon's next control tick (gains, speeds — the schema keeps
  them within the base's limits —, mode timings read on mode entry, vision thresholds, the
  camera's mount calibration, signals, battery thresholds);
* every other key is **refused with the reason** (the driver, the serial port, the robot's
  identity, the loop rate, the base's own limits: they are fixed when the driver starts).

``--persist`` writes the changed keys to the override file beside the config
(:func:`qbotd.config.robot.override_path`), which :func:`~qbotd.config.robot.load_robot_config`
applies after the file at the next start.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec

from qbotd.config.robot import RobotConfig, installed_driver_names
from qbotd.core.errors import ConfigError
from qbotd.core.toml import apply_overrides, convert, flatten, read_toml

SOURCE = "param"
"""How a refused value's error names its origin (a config file's errors name the file)."""

REFUSED: tuple[tuple[str, str], ...] = (
    ("robot.", "the robot's identity, driver and socket are fixed when the daemon starts; edit robot.toml and restart"),
    ("qbot2.", "the serial port is opened when the driver starts; edit robot.toml and restart"),
    ("fake.", "the fake world is joined when the driver starts; restart to change it"),
    ("limits.", "the base's own limits are fixed when the driver starts (it saturates against them); restart"),
    ("start_pose.", "odometry starts from the start pose; restart to move it"),
    ("calibration.", "read by the driver's odometry when it starts; restart (qbotd calibrate … --write saves it)"),
    ("control.rate_hz", "the control loop's rate is fixed at start; restart"),
    ("modes.detection_timeout_s", "mode timeouts are armed when the mode machine is built; restart"),
    ("modes.startup_frame_timeout_s", "used by startup only, which has finished"),
    ("modes.min_frame_rate_hz", "used by startup only, which has finished"),
    ("modes.initial_mode", "used by startup only, which has finished"),
    ("vision.calibration_file", "loaded at start; use `qbotd mode recalibrate` or restart"),
    ("camera.", "the camera is opened when the driver starts; only camera.height_m, forward_m and tilt_deg are live"),
)
LIVE_CAMERA = ("camera.height_m", "camera.forward_m", "camera.tilt_deg")
"""The camera's mount (its calibration) is live; the rest of ``[camera]`` opens the device."""


def values(config: RobotConfig) -> dict[str, Any]:
    """Every key of ``config`` with its value, flattened (``control.k_v`` → 1.2; arrays as lists)."""
    data = msgspec.to_builtins(config)
    data.pop("source", None)
    data.update(data.pop("drivers", {}))  # the drivers' own tables keep their names ([fake], [qbot2])
    return {k: list(v) if isinstance(v, tuple) else v for k, v in flatten(data).items()}


def refusal(key: str) -> str | None:
    """Why ``key`` cannot change while the daemon runs, or ``None`` when it is live."""
    if key in LIVE_CAMERA:
        return None
    if key.split(".", 1)[0] in installed_driver_names() and not key.startswith(("qbot2.", "fake.")):
        return "a driver's own table is read when the driver starts; edit robot.toml and restart"
    for prefix, reason in REFUSED:
        if key == prefix or (prefix.endswith(".") and key.startswith(prefix)):
            return reason
    return None


@dataclass(frozen=True, slots=True)
class Change:
    """One accepted parameter change (values as JSON/TOML builtins)."""

    key: str
    old: Any
    new: Any


def validate(config: RobotConfig, changes: Iterable[tuple[str, Any]]) -> tuple[RobotConfig, list[Change]]:
    """The config with ``changes`` applied, validated like the file; ``ConfigError`` otherwise.

    Unknown keys, refused keys (:func:`refusal`), values the schema rejects, non-finite numbers
    and cross-field violations are all one-line errors naming the key.
    """
    current = values(config)
    pairs = list(changes)
    if not pairs:
        raise ConfigError(f"{SOURCE}: nothing to set (expected KEY=VALUE)")
    for key, _ in pairs:
        if key not in current:
            near = ", ".join(k for k in current if k.split(".")[0] == key.split(".")[0]) or ", ".join(
                sorted({k.split(".")[0] for k in current})
            )
            raise ConfigError(f"{SOURCE}: {key}: unknown key (known here: {near})")
        reason = refusal(key)
        if reason is not None:
            raise ConfigError(f"{SOURCE}: {key}: not changeable while running: {reason}")
    data = apply_overrides(msgspec.to_builtins(config), pairs)
    new = convert(data, RobotConfig, SOURCE)
    for key, value in pairs:
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{SOURCE}: {key}: expected a finite number, got {value!r}")
    new.check(SOURCE)
    after = values(new)
    return new, [Change(key, current[key], after[key]) for key, _ in pairs if current[key] != after[key]]


def describe(config: RobotConfig, keys: Sequence[str] = ()) -> list[dict[str, Any]]:
    """``[{"key", "value", "live", "reason"}]`` for ``keys`` (all when empty); ``ConfigError`` if unknown."""
    current = values(config)
    for key in keys:
        if key not in current:
            raise ConfigError(f"{SOURCE}: {key}: unknown key")
    rows = []
    for key in keys or list(current):
        reason = refusal(key)
        rows.append({"key": key, "value": current[key], "live": reason is None, "reason": reason or ""})
    return rows


def persist(path: Path, changes: Iterable[Change]) -> Path:
    """Merge ``changes`` into the override file ``path`` (created if missing); returns it."""
    data = read_toml(path) if path.exists() else {}
    data = apply_overrides(data, [(c.key, c.new) for c in changes])
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(dump_toml(data, header="# Live parameters saved by `qbotd param set --persist`; applied after robot.toml.\n"))
    tmp.replace(path)
    return path


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as a TOML value")


def dump_toml(data: Mapping[str, Any], header: str = "") -> str:
    """Tables of scalars/arrays (what robot.toml holds) as TOML text, tables in key order."""
    lines = [header] if header else []
    scalars = {k: v for k, v in data.items() if not isinstance(v, Mapping)}
    lines += [f"{k} = {_toml_value(v)}" for k, v in scalars.items()]

    def table(name: str, body: Mapping[str, Any]) -> None:
        flat = {k: v for k, v in body.items() if not isinstance(v, Mapping)}
        if flat:
            lines.append(f"\n[{name}]")
            lines.extend(f"{k} = {_toml_value(v)}" for k, v in flat.items())
        for k, v in body.items():
            if isinstance(v, Mapping):
                table(f"{name}.{k}", v)

    for k, v in data.items():
        if isinstance(v, Mapping):
            table(k, v)
    return "\n".join(lines).lstrip("\n") + "\n"
