"""Consensus-based formation with offsets: line, triangle, or a circle around a point.

Each robot i has an offset o_i in the formation (slot by rank of its id among the robots alive,
so every robot computes the same assignment); ξ_i = p_i − o_i is its estimate of the formation
centre.  The law is consensus on ξ plus an optional pull toward an anchor c (the target, when one
is known):

    u_i = k Σ_j (ξ_j − ξ_i)/N_i + k_c (c − ξ_i) + v_c

With the fleet connected (everyone hears everyone on the mesh) the ξ_i agree exponentially and
the robots settle on the shape; with an anchor it sits on c.  Offsets are in the world frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from qbotd.behaviors.encircle import saturate_norm

Vec2 = tuple[float, float]
Shape = Literal["line", "triangle", "circle"]


@dataclass(frozen=True, slots=True)
class FormationParams:
    shape: Shape = "circle"
    spacing_m: float = 0.8
    gain: float = 0.8
    anchor_gain: float = 0.5
    max_speed_mps: float = 0.45


def offsets(shape: Shape, n: int, spacing_m: float) -> list[Vec2]:
    """Slot offsets (world frame, centred on the formation's centre) for ``n`` robots.

    line: along y, ``spacing_m`` apart, behind the centre by one spacing (the anchor stays in
    front of the line); triangle: rows of 1, 2, 3, … robots, ``spacing_m`` apart, centroid at the
    centre; circle: a regular polygon of side ``spacing_m`` (radius at least ``spacing_m``).
    """
    if n <= 0:
        return []
    if shape == "line":
        return [(-spacing_m, (k - (n - 1) / 2.0) * spacing_m) for k in range(n)]
    if shape == "triangle":
        pts: list[Vec2] = []
        row = 0
        while len(pts) < n:
            for k in range(row + 1):
                if len(pts) < n:
                    pts.append((-row * spacing_m * math.sqrt(3) / 2, (k - row / 2.0) * spacing_m))
            row += 1
        cx = sum(p[0] for p in pts) / n
        cy = sum(p[1] for p in pts) / n
        return [(p[0] - cx, p[1] - cy) for p in pts]
    radius = spacing_m if n < 2 else max(spacing_m, spacing_m / (2 * math.sin(math.pi / n)))
    return [(radius * math.cos(2 * math.pi * k / n), radius * math.sin(2 * math.pi * k / n)) for k in range(n)]


def slot_of(robot_id: str, alive_ids: Sequence[str]) -> int:
    """The slot index of ``robot_id``: its rank among the sorted ids alive."""
    return sorted(alive_ids).index(robot_id)


def formation_velocity(
    robot_id: str,
    positions: dict[str, Vec2],
    p: FormationParams,
    anchor: Vec2 | None = None,
    anchor_velocity: Vec2 = (0.0, 0.0),
) -> Vec2:
    """Nominal velocity for ``robot_id`` given every alive robot's position (including its own)."""
    ids = sorted(positions)
    slots = offsets(p.shape, len(ids), p.spacing_m)
    xi = {rid: (positions[rid][0] - slots[k][0], positions[rid][1] - slots[k][1]) for k, rid in enumerate(ids)}
    me = xi[robot_id]
    others = [xi[r] for r in ids if r != robot_id]
    ux = uy = 0.0
    if others:
        ux = p.gain * sum(o[0] - me[0] for o in others) / len(others)
        uy = p.gain * sum(o[1] - me[1] for o in others) / len(others)
    if anchor is not None:
        ux += p.anchor_gain * (anchor[0] - me[0]) + anchor_velocity[0]
        uy += p.anchor_gain * (anchor[1] - me[1]) + anchor_velocity[1]
    return saturate_norm((ux, uy), p.max_speed_mps)
