"""Load TOML into frozen msgspec Structs with one clear error per problem.

Error messages look like::

    config/robot.toml: limits.max_wheel_speed_mps: expected a float <= 0.7, got 0.9

Command-line overrides use the same key paths (``--set limits.max_wheel_speed_mps=0.5``) and are
validated by the same schema, so a flag can never smuggle in a value a file could not hold.
TOML can spell ``nan`` and ``inf``; no key of a robot, fleet or scenario file takes them
(:func:`load_struct` refuses them even where the schema gives no range, e.g. ``start_pose.x_m``).
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import msgspec

from qbotd.core.errors import ConfigError

T = TypeVar("T")

_AT = re.compile(r"^(?P<what>.*?)(?: - at `\$(?P<path>[^`]*)`)?$", re.DOTALL)


def _key_path(raw: str) -> str:
    """Turn msgspec's ``$.a.b[2]`` path into ``a.b[2]``."""
    return raw[1:] if raw.startswith(".") else raw


def _lookup(data: Any, path: str) -> tuple[bool, Any]:
    """Find the value at a msgspec path in the raw data, to quote it back to the user."""
    current = data
    for token in re.findall(r"\.?([^.\[\]]+)|\[(\d+)\]", path):
        key, index = token
        try:
            current = current[int(index)] if index else current[key]
        except (KeyError, IndexError, TypeError):
            return False, None
    return True, current


def _phrase(message: str, data: Any) -> tuple[str, str]:
    match = _AT.match(message)
    assert match is not None
    what, path = match.group("what"), _key_path(match.group("path") or "")
    what = what.replace("Expected", "expected").replace("`", "")
    what = re.sub(r"^expected (\w+)", r"expected a \1", what)
    if what.startswith("Object contains unknown field"):
        field = what.split()[-1]
        path = f"{path}.{field}" if path else field
        what = "unknown key (check the spelling; see config/ for the keys this version knows)"
    elif "got" not in what:
        found, value = _lookup(data, path)
        if found:
            what = f"{what}, got {value!r}"
    if what.startswith("Object missing required field"):
        field = what.split()[-1].split(",")[0]
        path = f"{path}.{field}" if path else field
        what = "required key is missing"
    return path or "(top level)", what


def convert(data: Mapping[str, Any], kind: type[T], source: str) -> T:
    """Validate ``data`` against ``kind``; raise ``ConfigError`` naming ``source`` on failure."""
    try:
        return msgspec.convert(data, kind, strict=False)
    except msgspec.ValidationError as exc:
        path, what = _phrase(str(exc), data)
        raise ConfigError(f"{source}: {path}: {what}") from None


def read_toml(path: Path) -> dict[str, Any]:
    """Read a TOML file, turning I/O and syntax problems into ``ConfigError``."""
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, expected a TOML file") from None
    except PermissionError:
        raise ConfigError(f"{path}: permission denied") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not UTF-8 text") from None


def parse_override(text: str) -> tuple[str, Any]:
    """Parse ``key.path=value`` where value is a TOML value (bare words are taken as strings)."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key or not re.fullmatch(r"[A-Za-z0-9_]+(\.[A-Za-z0-9_]+)*", key):
        raise ConfigError(f"--set {text!r}: expected KEY.PATH=VALUE, e.g. limits.max_wheel_speed_mps=0.5")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()
    return key, parsed


def apply_overrides(data: dict[str, Any], overrides: Iterable[tuple[str, Any]]) -> dict[str, Any]:
    """Return a copy of ``data`` with each ``(key.path, value)`` set (tables created as needed)."""
    out: dict[str, Any] = _deep_copy(data)
    for key, value in overrides:
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"override {key}: {part} is a value, not a table")
            node = child
        node[parts[-1]] = value
    return out


def flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` → ``{"a.b": 1}``: the key paths overrides use (lists stay values)."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        path = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, f"{path}."))
        else:
            out[path] = value
    return out


def _deep_copy(data: Mapping[str, Any]) -> dict[str, Any]:
    return {k: _deep_copy(v) if isinstance(v, Mapping) else v for k, v in data.items()}


def _nonfinite(data: Any, path: str = "") -> tuple[str, float] | None:
    """The key path and value of the first NaN or infinite number in ``data``, or ``None``."""
    if isinstance(data, float):
        return None if math.isfinite(data) else (path, data)
    if isinstance(data, Mapping):
        items: Iterable[tuple[str, Any]] = ((f"{path}.{k}" if path else str(k), v) for k, v in data.items())
    elif isinstance(data, list):
        items = ((f"{path}[{i}]", v) for i, v in enumerate(data))
    else:
        return None
    for sub_path, value in items:
        found = _nonfinite(value, sub_path)
        if found is not None:
            return found
    return None


def load_struct(
    path: Path | str,
    kind: type[T],
    overrides: Iterable[tuple[str, Any]] = (),
    *,
    source: str = "",
) -> T:
    """Read ``path``, apply ``overrides`` and validate into ``kind`` (every number finite).

    ``source`` names the input in errors (default: the path)."""
    path = Path(path)
    return validate(apply_overrides(read_toml(path), overrides), kind, source or str(path))


def validate(data: Mapping[str, Any], kind: type[T], source: str, prefix: str = "") -> T:
    """:func:`convert` plus "every number finite"; errors name ``source`` and key paths start
    with ``prefix`` (e.g. ``"fake."`` for a driver's own table)."""
    try:
        result = convert(data, kind, source)
    except ConfigError as exc:
        if not prefix:
            raise
        message = str(exc)
        raise ConfigError(message.replace(f"{source}: ", f"{source}: {prefix}", 1)) from None
    # After the schema (so an unknown key is reported as such), on the converted values (so a
    # string "nan" that the lax conversion turned into a float is caught too).
    found = _nonfinite(msgspec.to_builtins(result))
    if found is not None:
        raise ConfigError(f"{source}: {prefix}{found[0]}: expected a finite number, got {found[1]!r}")
    return result
