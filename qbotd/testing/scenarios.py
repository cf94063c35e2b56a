"""Scenarios built from Python data, validated like a scenario file."""

from __future__ import annotations

from typing import Any

from qbotd.core.toml import convert
from qbotd.world.scenario import Scenario


def scenario(**tables: Any) -> Scenario:
    """A validated scenario from Python data (defaults: one robot at the origin of a 40 m room)."""
    data: dict[str, Any] = {
        "name": "test",
        "room": {"min_x_m": -20.0, "min_y_m": -20.0, "max_x_m": 20.0, "max_y_m": 20.0},
        "robots": [{"name": "qbot1"}],
        "target": {"motion": {"kind": "static", "x_m": 15.0, "y_m": 15.0}},
    }
    data.update(tables)
    if "room" in tables and "target" not in tables:
        room = tables["room"]
        data["target"] = {"motion": {"kind": "static", "x_m": room["max_x_m"] - 0.3, "y_m": room["max_y_m"] - 0.3}}
    if "chamber" in tables:
        data.pop("room")
    return convert(data, Scenario, "test").check("test")
