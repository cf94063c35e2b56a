"""Docking: drive onto the Kobuki docking station with the dock's IR beacons (kobuki_core's algorithm).

The station emits IR in three sectors — left, centre, right, as seen from the station looking out —
each in a near and a far field; the base's three receivers (right, central, left) report which
sector codes they receive (:class:`~qbotd.drivers.contracts.DockIr`).  The state machine is
kobuki_core's ``DockDrive`` (``dock_drive_states.cpp``): the signals are OR-ed over the last
``signal_window`` readings, then

- **scan**: turn in place counter-clockwise (0.66 rad/s) with the central receiver; a centre code
  → *aligned*; left/right codes count where the robot is (``dock_detector``); after one full turn
  without the centre → *find stream*;
- **find stream**: turn toward the dock's centre line (clockwise when on its right) until the side
  receiver facing the dock sees the code of the robot's own side → *get stream*;
- **get stream**: drive straight (0.05 m/s) until that receiver sees the other side's code (the
  centre line is crossed) → *scan* again (slowly);
- **aligned** (far / near): drive at the dock (0.1 / 0.05 m/s), turning toward the centre line by
  the side code the central receiver sees; central code lost → *scan*;
- a **bumper** without charging backs off (−0.05 m/s for ``bump_steps``) and scans again; **charging**
  is *docked in*: stop, and after ``stable_steps`` the behavior is done and asks for ``stopped``.

One deviation: kobuki_core leaves *find stream* with ``dock_detector == 0`` undefined (it never saw
a side code); here it scans again.  Pure: the daemon passes the readings in ``ctx.extras``
(``"dock_ir"``, ``"charging"``), the pose for the turn count, the bumpers in ``ctx.safety``.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Literal

from qbotd.core.commands import STOP, VelocityCommand
from qbotd.behaviors.modes import ModeContext, ModeRequest, Step
from qbotd.core.robot import (
    DOCK_FAR_CENTER,
    DOCK_FAR_LEFT,
    DOCK_FAR_RIGHT,
    DOCK_NEAR_CENTER,
    DOCK_NEAR_LEFT,
    DOCK_NEAR_RIGHT,
    DockIr,
)
from qbotd.core.geometry import wrap_angle

DockState = Literal["idle", "scan", "find_stream", "get_stream", "aligned", "aligned_far", "aligned_near", "bumped", "docked_in", "done"]
NEAR = DOCK_NEAR_LEFT | DOCK_NEAR_CENTER | DOCK_NEAR_RIGHT
FAR = DOCK_FAR_LEFT | DOCK_FAR_CENTER | DOCK_FAR_RIGHT
LEFT = DOCK_FAR_LEFT | DOCK_NEAR_LEFT
RIGHT = DOCK_FAR_RIGHT | DOCK_NEAR_RIGHT
_ALIGNED_BANDS: tuple[tuple[int, int, int, int, float, float, DockState], ...] = (
    (NEAR, DOCK_NEAR_CENTER, DOCK_NEAR_LEFT, DOCK_NEAR_RIGHT, 0.05, 0.1, "aligned_near"),
    (FAR, DOCK_FAR_CENTER, DOCK_FAR_LEFT, DOCK_FAR_RIGHT, 0.1, 0.3, "aligned_far"),
)
"""(codes, centre code, left code, right code, speed m/s, turn rad/s, state) of the aligned approach."""
DOCK_IR = "dock_ir"
CHARGING = "charging"
"""``ctx.extras`` keys the daemon fills while docking."""


class DockingBehavior:
    """The docking mode (see the module docstring).  ``state`` is kobuki_core's state name."""

    def __init__(self, *, signal_window: int = 20, bump_steps: int = 10, stable_steps: int = 20) -> None:
        self.state: DockState = "idle"
        self._window: deque[tuple[int, int, int]] = deque(maxlen=signal_window)
        self._bump_steps = bump_steps
        self._stable_steps = stable_steps
        self._bumps = 0
        self._stable = 0
        self.dock_detector = 0
        self.rotated_turns = 0.0
        self._last_theta: float | None = None

    def _filtered(self, ir: DockIr) -> tuple[int, int, int]:
        self._window.append((ir.right, ir.central, ir.left))
        right = central = left = 0
        for r, c, l in self._window:
            right, central, left = right | r, central | c, left | l
        return right, central, left

    def step(self, ctx: ModeContext) -> Step:
        ir = ctx.extras.get(DOCK_IR)
        charging = bool(ctx.extras.get(CHARGING, False))
        if not isinstance(ir, DockIr):
            return Step(STOP)
        bumper = any(name.startswith("bumper") for name in ctx.safety.active())
        heading_step = 0.0
        if ctx.pose is not None:
            if self._last_theta is not None:
                heading_step = wrap_angle(ctx.pose.theta_rad - self._last_theta)
            self._last_theta = ctx.pose.theta_rad
        if charging:
            return self._docked(bumper)
        if bumper or self.state == "bumped":
            return self._bumped()
        v, w = self._update(self._filtered(ir), heading_step)
        return Step(VelocityCommand(v, w))

    def _docked(self, bumper: bool) -> Step:
        if bumper:  # kobuki_core's BUMPED_DOCK: ease off the contacts
            return Step(VelocityCommand(-0.01, 0.0))
        self.state = "docked_in"
        self._stable += 1
        if self._stable > self._stable_steps:
            self.state = "done"
            return Step(STOP, ModeRequest("stopped", "docked: charging"))
        return Step(STOP)

    def _bumped(self) -> Step:
        if self._bumps < self._bump_steps:
            self.state = "bumped"
            self._bumps += 1
            return Step(VelocityCommand(-0.05, 0.0))
        self._bumps = 0
        self.state = "scan"
        return Step(STOP)

    def _scan_again(self, w: float = 0.66) -> tuple[float, float]:
        self.dock_detector = 0
        self.rotated_turns = 0.0
        self.state = "scan"
        return 0.0, w

    def _update(self, signal: tuple[int, int, int], heading_step: float) -> tuple[float, float]:
        right, mid, left = signal
        state = self.state
        if state == "idle":
            return self._scan_again()
        if state == "scan":
            self.rotated_turns += heading_step / (2.0 * math.pi)
            if mid & (DOCK_FAR_CENTER | DOCK_NEAR_CENTER):
                self.state = "aligned"
                return 0.05, 0.0
            if mid & LEFT:
                self.dock_detector -= 1
                return 0.0, 0.66
            if mid & RIGHT:
                self.dock_detector += 1
                return 0.0, 0.66
            if mid:
                return 0.0, 0.10
            if abs(self.rotated_turns) > 1.0:
                self.state = "find_stream"
                return 0.0, 0.0
            return 0.0, 0.66
        if state == "find_stream":
            if self.dock_detector > 0:  # on the dock's right: turn clockwise until the left receiver sees the right code
                if left & RIGHT:
                    self.state = "get_stream"
                    return 0.05, 0.0
                return 0.0, -0.33
            if self.dock_detector < 0:
                if right & LEFT:
                    self.state = "get_stream"
                    return 0.05, 0.0
                return 0.0, 0.33
            return self._scan_again()
        if state == "get_stream":
            if self.dock_detector > 0 and left & LEFT or self.dock_detector < 0 and right & RIGHT:
                return self._scan_again(0.10)
            if self.dock_detector == 0:
                return self._scan_again()
            return 0.05, 0.0
        # aligned, aligned_far, aligned_near
        if not mid:
            self.state = "scan"
            return 0.0, 0.66
        # Near codes first, then far (kobuki_core's order): centred → straight, a side → turn to the line.
        for band, centre, left_code, right_code, v, w, name in _ALIGNED_BANDS:
            seen = mid & band
            if seen in (centre, band):
                self.state = name
                return v, 0.0
            if mid & left_code:
                self.state = name
                return v, w
            if mid & right_code:
                self.state = name
                return v, -w
        return self._scan_again()
