"""What the synthetic Kinect sees: a snapshot of the world's geometry and light.

The world (``qbotd.world.world``) produces a ``Scene`` each time a camera renders; the renderer
(``qbotd.world.render``) turns a ``Scene`` plus a camera pose into RGB-D.  Positions are in the
world frame (REP-103, z up, floor at z = 0), metres; colours are linear-ish sRGB 0–255 albedo.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from qbotd.core.camera import CameraMount
from qbotd.core.geometry import Pose2D

Rgb = tuple[int, int, int]


@dataclass(frozen=True, slots=True)
class Sphere:
    """A ball (the target, or a distractor of another colour)."""

    x_m: float
    y_m: float
    z_m: float
    radius_m: float
    color: Rgb
    is_target: bool = False


@dataclass(frozen=True, slots=True)
class Cylinder:
    """An upright cylinder standing on the floor: how another robot looks (0.35 m disc)."""

    x_m: float
    y_m: float
    radius_m: float
    height_m: float
    color: Rgb
    name: str = ""


@dataclass(frozen=True, slots=True)
class Box:
    """A box standing on the floor, rotated ``yaw_rad`` about z."""

    x_m: float
    y_m: float
    size_x_m: float
    size_y_m: float
    height_m: float
    color: Rgb
    yaw_rad: float = 0.0


@dataclass(frozen=True, slots=True)
class RectRoom:
    """Walls of an axis-aligned rectangular room."""

    min_x_m: float
    min_y_m: float
    max_x_m: float
    max_y_m: float
    height_m: float = 1.0
    color: Rgb = (200, 200, 195)


@dataclass(frozen=True, slots=True)
class CircularChamber:
    """The seed's circular chamber: a cylindrical wall around (x, y)."""

    x_m: float
    y_m: float
    radius_m: float
    height_m: float = 0.6
    color: Rgb = (190, 190, 200)


@dataclass(frozen=True, slots=True)
class Lighting:
    """Ambient plus one directional light; ``level`` scales everything (1.0 = the lab's usual)."""

    level: float = 1.0
    ambient: float = 0.45
    direction: tuple[float, float, float] = (0.3, 0.2, -0.93)
    """Direction the light travels (pointing down into the room)."""


@dataclass(frozen=True, slots=True)
class Scene:
    """Everything visible at one instant."""

    spheres: tuple[Sphere, ...] = ()
    cylinders: tuple[Cylinder, ...] = ()
    boxes: tuple[Box, ...] = ()
    room: RectRoom | None = None
    chamber: CircularChamber | None = None
    floor_color: Rgb = (120, 110, 100)
    lighting: Lighting = field(default_factory=Lighting)
    stamp_s: float = 0.0

    def without(self, name: str) -> Scene:
        """The scene minus the robot called ``name`` (a camera does not see its own body)."""
        return Scene(
            self.spheres,
            tuple(c for c in self.cylinders if c.name != name),
            self.boxes,
            self.room,
            self.chamber,
            self.floor_color,
            self.lighting,
            self.stamp_s,
        )


@dataclass(frozen=True, slots=True)
class CameraPose:
    """Where a camera is: the robot's pose plus its mount (see ``qbotd.core.camera``)."""

    robot: Pose2D
    height_m: float = 0.30
    forward_m: float = 0.10
    tilt_rad: float = 0.0

    @classmethod
    def on(cls, robot: Pose2D, mount: CameraMount) -> CameraPose:
        """The camera of a robot at ``robot`` carrying it on ``mount``."""
        return cls(robot, mount.height_m, mount.forward_m, mount.tilt_rad)
