"""Logging: JSON lines off a TTY, robot id and component on every line, stdlib loggers routed."""

from __future__ import annotations

import json
import subprocess
import sys

SCRIPT = """
import logging
from qbotd.core.logsetup import configure, get_logger
configure("qbot7", "info")
get_logger("vision").info("frame_processed", ms=0.8)
logging.getLogger("zmq").warning("socket closed")
logging.getLogger("transitions").info("entered state follow")
get_logger("control").debug("hidden at info")
try:
    1 / 0
except ZeroDivisionError:
    get_logger("control").exception("task crashed")
"""


def _lines() -> list[dict[str, object]]:
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=30, check=True)
    return [json.loads(line) for line in out.stdout.splitlines()]


def test_json_lines_carry_robot_and_component() -> None:
    lines = _lines()
    first = lines[0]
    assert first["event"] == "frame_processed"
    assert first["robot_id"] == "qbot7"
    assert first["component"] == "vision"
    assert first["level"] == "info"
    assert first["ms"] == 0.8
    assert str(first["timestamp"]).endswith("Z")


def test_stdlib_loggers_go_through_the_same_pipeline() -> None:
    zmq_line = next(line for line in _lines() if line["event"] == "socket closed")
    assert zmq_line["robot_id"] == "qbot7"
    assert zmq_line["component"] == "zmq"
    assert zmq_line["level"] == "warning"


def test_levels_filter_and_transitions_is_quietened() -> None:
    events = [line["event"] for line in _lines()]
    assert "hidden at info" not in events
    assert "entered state follow" not in events


def test_exceptions_are_rendered_into_the_line() -> None:
    crash = next(line for line in _lines() if line["event"] == "task crashed")
    assert "ZeroDivisionError" in str(crash["exception"])
