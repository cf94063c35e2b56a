"""Helpers shared by the CLI modules: errors, JSON output, common options."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from qbotd.config import RobotConfig, load_robot_config
from qbotd.core.errors import QbotdError
from qbotd.core.jsonsafe import finite_json
from qbotd.core.toml import parse_override


class CliError(QbotdError):
    """A user-facing failure of a command (bad arguments, unusable input): printed as one line,
    exit code ``exit_code`` (1 unless given)."""


def print_json(payload: Any) -> None:
    """Print one JSON object on stdout (NaN/inf become null so every reader can parse it)."""
    sys.stdout.write(json.dumps(finite_json(payload), sort_keys=True) + "\n")
    sys.stdout.flush()


def add_config_options(parser: argparse.ArgumentParser) -> None:
    """``--config FILE`` and repeatable ``--set KEY.PATH=VALUE`` overrides."""
    parser.add_argument("--config", type=Path, default=None, help="robot.toml (default: $QBOTD_CONFIG, /etc/qbotd/robot.toml, the packaged robot.toml)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help="override a config value, e.g. control.standoff_m=1.0")


def robot_config_from_args(args: argparse.Namespace, extra: list[tuple[str, Any]] | None = None) -> RobotConfig:
    """Load the robot config named by ``--config`` with ``--set`` and flag overrides applied."""
    overrides = [parse_override(text) for text in args.overrides]
    overrides.extend(extra or [])
    return load_robot_config(args.config, overrides)


def existing_file(text: str) -> Path:
    """argparse type: a path that must exist and be a file."""
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text}: no such file")
    return path


def _integer(text: str, low: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {value}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    return _integer(text, 1)


def non_negative_int(text: str) -> int:
    """argparse type: an integer >= 0 (seeds: numpy refuses negative ones)."""
    return _integer(text, 0)


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text}")
    return value


def finite_float(text: str) -> float:
    """argparse type: any finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text}")
    return value
