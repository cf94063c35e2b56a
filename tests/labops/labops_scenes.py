"""Scenario bodies the labops tests share."""

from __future__ import annotations

HIDDEN = """
    # the ball lies behind a wall of boxes: a robot in detection keeps turning
    name = "nothing"
    [room]
    min_x_m = -3.0
    min_y_m = -3.0
    max_x_m = 3.0
    max_y_m = 3.0
    [[robots]]
    name = "qbot1"
    [[boxes]]
    x_m = 1.8
    y_m = 0.0
    size_x_m = 0.3
    size_y_m = 1.6
    height_m = 0.6
    [target]
    motion = { kind = "static", x_m = 2.4, y_m = 0.0 }
"""
