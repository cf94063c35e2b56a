"""The fake world's docking station: its IR beacon field and its charging contacts.

Modelled on the Kobuki dock: the station at (x, y) faces ``facing`` and emits three sectors as
seen from it looking out — left (φ > ``side_min``), centre (|φ| < ``center_half``; the bands
overlap, as the real ones do) and right — out to ``field_half`` either side, in a near field
(≤ ``near_m``) and a far field (≤ ``far_m``).  Each of the robot's three receivers (right,
central, left, pointing ``receiver_angle`` apart) reports the codes of the sector the robot is in
when the station lies within its field of view.  A robot whose centre reaches the contacts
(``radius`` in front of the station) nearly square and centred is docked: held there and charging.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from qbotd.core.robot import (
    DOCK_FAR_CENTER,
    DOCK_FAR_LEFT,
    DOCK_FAR_RIGHT,
    DOCK_NEAR_CENTER,
    DOCK_NEAR_LEFT,
    DOCK_NEAR_RIGHT,
    DockIr,
)
from qbotd.core.geometry import Pose2D, wrap_angle


@dataclass(frozen=True, slots=True)
class DockStation:
    x_m: float
    y_m: float
    facing_rad: float
    near_m: float = 0.6
    far_m: float = 3.0
    field_half_rad: float = math.radians(60.0)
    center_half_rad: float = math.radians(10.0)
    side_min_rad: float = math.radians(2.0)
    receiver_angle_rad: float = math.radians(55.0)
    side_fov_half_rad: float = math.radians(30.0)
    central_fov_half_rad: float = math.radians(30.0)
    contact_lateral_m: float = 0.06
    contact_heading_rad: float = math.radians(30.0)

    def in_dock_frame(self, x_m: float, y_m: float) -> tuple[float, float]:
        c, s = math.cos(self.facing_rad), math.sin(self.facing_rad)
        dx, dy = x_m - self.x_m, y_m - self.y_m
        return c * dx + s * dy, -s * dx + c * dy

    def codes(self, x_m: float, y_m: float) -> int:
        """The sector codes emitted at a point (0 outside the field)."""
        xd, yd = self.in_dock_frame(x_m, y_m)
        r = math.hypot(xd, yd)
        phi = math.atan2(yd, xd)
        if xd <= 0.0 or r > self.far_m or abs(phi) > self.field_half_rad:
            return 0
        near = r <= self.near_m
        bits = 0
        if phi > self.side_min_rad:
            bits |= DOCK_FAR_LEFT | (DOCK_NEAR_LEFT if near else 0)
        if phi < -self.side_min_rad:
            bits |= DOCK_FAR_RIGHT | (DOCK_NEAR_RIGHT if near else 0)
        if abs(phi) < self.center_half_rad:
            bits |= DOCK_FAR_CENTER | (DOCK_NEAR_CENTER if near else 0)
        return bits

    def receivers(self, pose: Pose2D, stamp_s: float = 0.0) -> DockIr:
        """What the robot's right, central and left receivers see at ``pose``."""
        code = self.codes(pose.x_m, pose.y_m)
        if not code:
            return DockIr(stamp_s)
        bearing = wrap_angle(math.atan2(self.y_m - pose.y_m, self.x_m - pose.x_m) - pose.theta_rad)

        def sees(axis: float, fov: float) -> int:
            return code if abs(wrap_angle(bearing - axis)) <= fov else 0

        a = self.receiver_angle_rad
        return DockIr(stamp_s, sees(-a, self.side_fov_half_rad), sees(0.0, self.central_fov_half_rad), sees(a, self.side_fov_half_rad))

    def contact(self, pose: Pose2D, radius_m: float) -> tuple[bool, float]:
        """(on the contacts, how far the robot's centre is inside the contact line): docked when
        centred and square; the second value pushes it back out."""
        xd, yd = self.in_dock_frame(pose.x_m, pose.y_m)
        square = abs(wrap_angle(pose.theta_rad - (self.facing_rad + math.pi))) <= self.contact_heading_rad
        centred = abs(yd) <= self.contact_lateral_m
        if not (square and centred) or xd > radius_m + 0.005:
            return False, 0.0
        return True, max(0.0, radius_m - xd)
