"""Scripted target motion: the ball's position and velocity as a pure function of time.

Each motion of the scenario format (static, line, circle, figure8, random_walk) becomes a
:class:`TargetPath` whose ``state(t_s)`` gives the same answer for the same ``t_s`` whatever order
it is queried in (the random walk is generated from a seeded generator in fixed 0.1 s steps from
t = 0 and cached).  Every path stays inside the walls (the ball's surface never crosses them) and
never exceeds the scenario's ``speed_mps`` (≤ 0.7 m/s, validated by the scenario loader).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qbotd.world.scenario import (
    CircleMotion,
    Figure8Motion,
    LineMotion,
    Motion,
    RandomWalkMotion,
    Scenario,
    StaticMotion,
)

WALK_STEP_S = 0.1
"""Random-walk heading update period, seconds."""


@dataclass(frozen=True, slots=True)
class TargetState:
    """The ball's centre on the floor plane (m) and its velocity (m/s) at ``t_s``."""

    t_s: float
    x_m: float
    y_m: float
    vx_mps: float = 0.0
    vy_mps: float = 0.0

    @property
    def speed_mps(self) -> float:
        return math.hypot(self.vx_mps, self.vy_mps)


def _triangle(start: float, velocity: float, lo: float, hi: float, t_s: float) -> tuple[float, float]:
    """1-D motion at constant speed bouncing between ``lo`` and ``hi``: (position, velocity)."""
    span = hi - lo
    if span <= 0.0 or velocity == 0.0:
        return start, 0.0 if span <= 0.0 else velocity
    unfolded = (start - lo + velocity * t_s) % (2.0 * span)
    if unfolded <= span:
        return lo + unfolded, velocity
    return hi - (unfolded - span), -velocity


class _Walls:
    """The ball-centre region: the room shrunk by the ball's radius (+ margin)."""

    def __init__(self, scenario: Scenario, inset_m: float) -> None:
        self.scenario = scenario
        self.inset_m = inset_m
        self.rect = scenario.room is not None

    def reflect(self, x: float, y: float, hx: float, hy: float) -> tuple[float, float, float, float]:
        """Fold a point that left the region back inside, mirroring its direction (hx, hy)."""
        s = self.scenario
        if s.room is not None:
            lo_x, hi_x = s.room.min_x_m + self.inset_m, s.room.max_x_m - self.inset_m
            lo_y, hi_y = s.room.min_y_m + self.inset_m, s.room.max_y_m - self.inset_m
            if x < lo_x or x > hi_x:
                x, hx = (2 * lo_x - x if x < lo_x else 2 * hi_x - x), -hx
            if y < lo_y or y > hi_y:
                y, hy = (2 * lo_y - y if y < lo_y else 2 * hi_y - y), -hy
            return min(max(x, lo_x), hi_x), min(max(y, lo_y), hi_y), hx, hy
        assert s.chamber is not None
        c = s.chamber
        limit = c.radius_m - self.inset_m
        dx, dy = x - c.x_m, y - c.y_m
        dist = math.hypot(dx, dy)
        if dist <= limit:
            return x, y, hx, hy
        nx, ny = dx / dist, dy / dist
        inside = max(0.0, 2 * limit - dist)
        dot = hx * nx + hy * ny
        return c.x_m + nx * inside, c.y_m + ny * inside, hx - 2 * dot * nx, hy - 2 * dot * ny


class TargetPath:
    """The scenario's target motion, queried by time."""

    def __init__(self, scenario: Scenario) -> None:
        self.motion: Motion = scenario.target.motion
        self.radius_m = scenario.target.diameter_m / 2.0
        self._scenario = scenario
        self._figure8_rate = 0.0
        if isinstance(self.motion, Figure8Motion):
            a, b = self.motion.half_width_m, self.motion.half_height_m
            phi = np.linspace(0.0, 2.0 * math.pi, 4001)
            peak = float(np.max(np.hypot(a * np.cos(phi), 2.0 * b * np.cos(2.0 * phi))))
            self._figure8_rate = self.motion.speed_mps / peak
        self._walk: list[tuple[float, float, float, float]] = []
        if isinstance(self.motion, RandomWalkMotion):
            self._walk_walls = _Walls(scenario, self.radius_m + self.motion.margin_m)
            self._walk_rng = np.random.default_rng(self.motion.seed)
            heading = float(self._walk_rng.uniform(-math.pi, math.pi))
            self._walk.append((self.motion.x_m, self.motion.y_m, math.cos(heading), math.sin(heading)))

    def state(self, t_s: float) -> TargetState:
        """Position and velocity at ``t_s`` (seconds of world time, t ≥ 0)."""
        t_s = max(0.0, t_s)
        m = self.motion
        if isinstance(m, StaticMotion):
            return TargetState(t_s, m.x_m, m.y_m)
        if isinstance(m, CircleMotion):
            rate = (m.speed_mps / m.radius_m) * (-1.0 if m.clockwise else 1.0)
            phi = math.radians(m.phase_deg) + rate * t_s
            return TargetState(
                t_s,
                m.x_m + m.radius_m * math.cos(phi),
                m.y_m + m.radius_m * math.sin(phi),
                -m.radius_m * rate * math.sin(phi),
                m.radius_m * rate * math.cos(phi),
            )
        if isinstance(m, Figure8Motion):
            rate = self._figure8_rate
            phi = rate * t_s
            return TargetState(
                t_s,
                m.x_m + m.half_width_m * math.sin(phi),
                m.y_m + m.half_height_m * math.sin(2.0 * phi),
                m.half_width_m * rate * math.cos(phi),
                2.0 * m.half_height_m * rate * math.cos(2.0 * phi),
            )
        if isinstance(m, LineMotion):
            return self._line(m, t_s)
        return self._random_walk(m, t_s)

    def _line(self, m: LineMotion, t_s: float) -> TargetState:
        vx = m.speed_mps * math.cos(math.radians(m.heading_deg))
        vy = m.speed_mps * math.sin(math.radians(m.heading_deg))
        room = self._scenario.room
        if room is not None:
            r = self.radius_m
            x, vx = _triangle(m.x_m, vx, room.min_x_m + r, room.max_x_m - r, t_s)
            y, vy = _triangle(m.y_m, vy, room.min_y_m + r, room.max_y_m - r, t_s)
            return TargetState(t_s, x, y, vx, vy)
        # Circular chamber: a billiard; walk the chords (each reflection exact).
        x, y, remaining = m.x_m, m.y_m, t_s
        chamber = self._scenario.chamber
        assert chamber is not None
        limit = chamber.radius_m - self.radius_m
        for _ in range(1_000_000):
            # Time to the wall: |p + v τ − c| = limit.
            px, py = x - chamber.x_m, y - chamber.y_m
            a = vx * vx + vy * vy
            b = 2.0 * (px * vx + py * vy)
            c = px * px + py * py - limit * limit
            tau = (-b + math.sqrt(max(0.0, b * b - 4.0 * a * c))) / (2.0 * a) if a > 0 else math.inf
            if tau >= remaining:
                return TargetState(t_s, x + vx * remaining, y + vy * remaining, vx, vy)
            x, y, remaining = x + vx * tau, y + vy * tau, remaining - tau
            dist = math.hypot(x - chamber.x_m, y - chamber.y_m)
            nx, ny = (x - chamber.x_m) / dist, (y - chamber.y_m) / dist
            dot = vx * nx + vy * ny
            vx, vy = vx - 2.0 * dot * nx, vy - 2.0 * dot * ny
            # Nudge inside so the next root is the far wall, not this one.
            x, y = x - nx * 1e-12, y - ny * 1e-12
        raise RuntimeError("line motion did not converge")  # pragma: no cover

    def _random_walk(self, m: RandomWalkMotion, t_s: float) -> TargetState:
        index = int(t_s / WALK_STEP_S)
        while len(self._walk) <= index + 1:
            x, y, hx, hy = self._walk[-1]
            turn = float(self._walk_rng.normal(0.0, m.turn_std_radps)) * WALK_STEP_S
            c, s = math.cos(turn), math.sin(turn)
            hx, hy = c * hx - s * hy, s * hx + c * hy
            nx, ny = x + hx * m.speed_mps * WALK_STEP_S, y + hy * m.speed_mps * WALK_STEP_S
            nx, ny, hx, hy = self._walk_walls.reflect(nx, ny, hx, hy)
            norm = math.hypot(hx, hy)
            self._walk.append((nx, ny, hx / norm, hy / norm))
        x0, y0, _, _ = self._walk[index]
        x1, y1, _, _ = self._walk[index + 1]
        frac = (t_s - index * WALK_STEP_S) / WALK_STEP_S
        vx, vy = (x1 - x0) / WALK_STEP_S, (y1 - y0) / WALK_STEP_S
        return TargetState(t_s, x0 + (x1 - x0) * frac, y0 + (y1 - y0) * frac, vx, vy)
