"""Planar geometry shared by every layer: poses, angle wrapping, frame changes.

Frames follow REP-103: x forward, y left, θ counter-clockwise from x, angles in radians,
lengths in metres.  ``wrap_angle`` maps to (−π, π].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

TWO_PI = 2.0 * math.pi


def wrap_angle(angle_rad: float) -> float:
    """Wrap an angle to (−π, π] (π stays π, −π becomes π)."""
    wrapped = math.fmod(angle_rad + math.pi, TWO_PI)
    if wrapped <= 0.0:
        wrapped += TWO_PI
    return wrapped - math.pi


@dataclass(frozen=True, slots=True)
class Pose2D:
    """A planar pose: position in metres and heading in radians (REP-103)."""

    x_m: float = 0.0
    y_m: float = 0.0
    theta_rad: float = 0.0

    def to_world(self, x_m: float, y_m: float) -> tuple[float, float]:
        """Map a point from this pose's body frame into the frame the pose is expressed in."""
        c, s = math.cos(self.theta_rad), math.sin(self.theta_rad)
        return self.x_m + c * x_m - s * y_m, self.y_m + s * x_m + c * y_m

    def to_body(self, x_m: float, y_m: float) -> tuple[float, float]:
        """Map a point from the pose's parent frame into this pose's body frame."""
        dx, dy = x_m - self.x_m, y_m - self.y_m
        c, s = math.cos(self.theta_rad), math.sin(self.theta_rad)
        return c * dx + s * dy, -s * dx + c * dy

    def distance_to(self, other: Pose2D) -> float:
        """Euclidean distance between the two positions, metres."""
        return math.hypot(other.x_m - self.x_m, other.y_m - self.y_m)

    def as_dict(self) -> dict[str, float]:
        """The JSON shape used by the CLI and the status socket."""
        return {"x_m": self.x_m, "y_m": self.y_m, "theta_rad": self.theta_rad}
