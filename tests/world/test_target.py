"""Scripted target motion: speed limit, room bounds, velocity consistent with position, determinism."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from qbotd.testing.scenarios import scenario
from qbotd.world.scenario import MAX_TARGET_SPEED_MPS
from qbotd.world.target import TargetPath

ROOM = {"min_x_m": -3.0, "min_y_m": -2.0, "max_x_m": 3.0, "max_y_m": 2.0}
CHAMBER = {"radius_m": 2.5}

MOTIONS: list[tuple[str, dict[str, Any], dict[str, Any]]] = [
    ("circle", {"room": ROOM}, {"kind": "circle", "radius_m": 0.6, "speed_mps": 0.7}),
    ("circle-cw", {"room": ROOM}, {"kind": "circle", "x_m": 1.0, "radius_m": 1.2, "speed_mps": 0.3, "clockwise": True}),
    ("figure8", {"room": ROOM}, {"kind": "figure8", "half_width_m": 2.0, "half_height_m": 1.0, "speed_mps": 0.7}),
    ("line", {"room": ROOM}, {"kind": "line", "heading_deg": 37.0, "speed_mps": 0.7}),
    ("line-chamber", {"chamber": CHAMBER}, {"kind": "line", "x_m": 0.3, "heading_deg": 71.0, "speed_mps": 0.7}),
    ("walk", {"room": ROOM}, {"kind": "random_walk", "speed_mps": 0.7, "turn_std_radps": 3.0, "seed": 5}),
    ("walk-chamber", {"chamber": CHAMBER}, {"kind": "random_walk", "speed_mps": 0.5, "turn_std_radps": 1.0, "seed": 2}),
]


def _path(where: dict[str, Any], motion: dict[str, Any]) -> TargetPath:
    robots = [{"name": "qbot1", "x_m": 0.0, "y_m": 0.0}]
    return TargetPath(scenario(**where, robots=robots, target={"motion": motion}))


def _inside(where: dict[str, Any], x: float, y: float, r: float) -> bool:
    if "room" in where:
        room = where["room"]
        return room["min_x_m"] + r - 1e-9 <= x <= room["max_x_m"] - r + 1e-9 and room["min_y_m"] + r - 1e-9 <= y <= room["max_y_m"] - r + 1e-9
    return math.hypot(x, y) + r <= where["chamber"]["radius_m"] + 1e-9


@pytest.mark.parametrize(("where", "motion"), [m[1:] for m in MOTIONS], ids=[m[0] for m in MOTIONS])
def test_motion_obeys_speed_limit_and_stays_inside(where: dict[str, Any], motion: dict[str, Any]) -> None:
    path = _path(where, motion)
    dt = 0.01
    times = np.arange(0.0, 120.0, dt)
    states = [path.state(float(t)) for t in times]
    speed = motion["speed_mps"]
    xs = np.array([s.x_m for s in states])
    ys = np.array([s.y_m for s in states])
    for s in states:
        assert s.speed_mps <= speed + 1e-9 <= MAX_TARGET_SPEED_MPS + 1e-9
        assert _inside(where, s.x_m, s.y_m, 0.12), (s, where)
    # The reported velocity is the derivative of the position (away from bounces/turns).
    fd = np.hypot(np.diff(xs), np.diff(ys)) / dt
    assert float(np.max(fd)) <= speed * (1 + 1e-6) + 1e-9
    moved = float(np.hypot(xs - xs[0], ys - ys[0]).max())
    assert moved > 0.5  # it really moves


def test_circle_is_the_scripted_circle() -> None:
    path = _path({"room": ROOM}, {"kind": "circle", "radius_m": 0.6, "speed_mps": 0.3})
    for t in (0.0, 1.0, 7.3, 100.0):
        s = path.state(t)
        assert math.hypot(s.x_m, s.y_m) == pytest.approx(0.6)
        assert s.speed_mps == pytest.approx(0.3)
        assert math.atan2(s.y_m, s.x_m) == pytest.approx(math.remainder(0.5 * t, 2 * math.pi), abs=1e-9)


def test_line_bounces_back_mirror_like() -> None:
    path = _path({"room": ROOM}, {"kind": "line", "heading_deg": 0.0, "speed_mps": 0.5})
    hit = (3.0 - 0.12) / 0.5
    before, after = path.state(hit - 1.0), path.state(hit + 1.0)
    assert before.x_m == pytest.approx(after.x_m) and before.vx_mps == pytest.approx(-after.vx_mps)


def test_random_walk_is_seeded_and_order_independent() -> None:
    motion = {"kind": "random_walk", "speed_mps": 0.4, "seed": 9}
    forward = _path({"room": ROOM}, motion)
    backward = _path({"room": ROOM}, motion)
    times = [0.0, 3.3, 17.05, 42.0]
    a = [forward.state(t) for t in times]
    b = [backward.state(t) for t in reversed(times)][::-1]
    assert a == b
    other = _path({"room": ROOM}, {**motion, "seed": 10})
    assert other.state(20.0) != a[2] and other.state(17.05) != a[2]


def test_static_stays() -> None:
    path = _path({"room": ROOM}, {"kind": "static", "x_m": 1.0, "y_m": -1.0})
    s = path.state(50.0)
    assert (s.x_m, s.y_m, s.speed_mps) == (1.0, -1.0, 0.0)
