"""Planar contact geometry between robot discs and everything else in the world.

Every function returns a :class:`Contact` with a *signed* depth (positive = overlapping, negative =
gap) and the unit normal along which the disc must move to separate, so the world can both resolve
penetration (push back by ``depth_m``) and keep a contact "on" with hysteresis while a robot
presses against a wall.  Robots are discs on the floor; the ball, distractor spheres, the other
robots, box footprints and the walls are all treated in the floor plane.
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

from qbotd.core.geometry import Pose2D
from qbotd.world.scene import Box, CircularChamber, RectRoom

BumperSide = Literal["left", "center", "right"]

CENTER_HALF_ANGLE_RAD = math.radians(30.0)
"""Contacts within ±30° of straight ahead press the centre bumper."""
SIDE_LIMIT_RAD = math.radians(100.0)
"""The Kobuki's bumper covers the front half (+10° each side); contacts further back press none."""


class Contact(NamedTuple):
    """Disc contact: ``depth_m`` > 0 overlaps; (nx, ny) points away from the obstacle.

    A named tuple (immutable like a frozen dataclass, ~3× cheaper to build): the world builds
    several per robot per substep."""

    depth_m: float
    nx: float
    ny: float


def disc_disc(x_m: float, y_m: float, radius_m: float, ox_m: float, oy_m: float, oradius_m: float) -> Contact:
    """Disc at (x, y) against a disc at (ox, oy); the normal points from the other towards this one."""
    dx, dy = x_m - ox_m, y_m - oy_m
    dist = math.hypot(dx, dy)
    if dist < 1e-12:
        return Contact(radius_m + oradius_m, 1.0, 0.0)
    return Contact(radius_m + oradius_m - dist, dx / dist, dy / dist)


def disc_room(x_m: float, y_m: float, radius_m: float, room: RectRoom) -> list[tuple[str, Contact]]:
    """The disc against each of the four walls of a rectangular room (inside it)."""
    return [
        ("wall_west", Contact(room.min_x_m + radius_m - x_m, 1.0, 0.0)),
        ("wall_east", Contact(x_m + radius_m - room.max_x_m, -1.0, 0.0)),
        ("wall_south", Contact(room.min_y_m + radius_m - y_m, 0.0, 1.0)),
        ("wall_north", Contact(y_m + radius_m - room.max_y_m, 0.0, -1.0)),
    ]


def disc_chamber(x_m: float, y_m: float, radius_m: float, chamber: CircularChamber) -> Contact:
    """The disc inside the circular chamber's wall; the normal points back towards the centre."""
    dx, dy = x_m - chamber.x_m, y_m - chamber.y_m
    dist = math.hypot(dx, dy)
    if dist < 1e-12:
        return Contact(radius_m - chamber.radius_m, 1.0, 0.0)
    return Contact(dist + radius_m - chamber.radius_m, -dx / dist, -dy / dist)


def disc_box(x_m: float, y_m: float, radius_m: float, box: Box) -> Contact:
    """The disc against a (rotated) box footprint, outside it."""
    c, s = math.cos(box.yaw_rad), math.sin(box.yaw_rad)
    dx, dy = x_m - box.x_m, y_m - box.y_m
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    hx, hy = box.size_x_m / 2.0, box.size_y_m / 2.0
    qx, qy = min(max(lx, -hx), hx), min(max(ly, -hy), hy)
    ex, ey = lx - qx, ly - qy
    dist = math.hypot(ex, ey)
    if dist > 1e-12:
        nlx, nly = ex / dist, ey / dist
        depth = radius_m - dist
    else:
        # Centre inside the box: leave through the nearest face.
        faces = [(hx - lx, 1.0, 0.0), (lx + hx, -1.0, 0.0), (hy - ly, 0.0, 1.0), (ly + hy, 0.0, -1.0)]
        inner, nlx, nly = min(faces)
        depth = radius_m + inner
    return Contact(depth, c * nlx - s * nly, s * nlx + c * nly)


def bumper_side(pose: Pose2D, contact: Contact) -> BumperSide | None:
    """Which bumper a contact presses: the contact point lies at −normal from the robot's centre."""
    bearing = math.atan2(-contact.ny, -contact.nx) - pose.theta_rad
    bearing = math.atan2(math.sin(bearing), math.cos(bearing))
    if abs(bearing) <= CENTER_HALF_ANGLE_RAD:
        return "center"
    if abs(bearing) > SIDE_LIMIT_RAD:
        return None
    return "left" if bearing > 0 else "right"
