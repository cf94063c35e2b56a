"""The scenario format: one TOML file describes a fake world (room, obstacles, robots, target, light).

Loaded with :func:`qbotd.core.toml.load_struct`, so every problem (unknown key, wrong type, a
speed over 0.7 m/s, a robot outside the room) is one ``ConfigError`` naming the file and the key
path.  All structs are frozen; lengths in metres, angles in degrees where the key says ``_deg``,
colours as ``[r, g, b]`` 0–255.  See ``docs/world.md`` for the full schema and
``config/scenarios/*.toml`` for examples.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec

from qbotd.core import defaults
from qbotd.core.errors import ConfigError
from qbotd.core.robot import RobotId
from qbotd.core.toml import load_struct

MAX_TARGET_SPEED_MPS = 0.7
"""The target never moves faster than a QBot2 can drive (issue 2)."""

UInt8 = Annotated[int, msgspec.Meta(ge=0, le=255)]
Color = tuple[UInt8, UInt8, UInt8]
Positive = Annotated[float, msgspec.Meta(gt=0.0)]
NonNegative = Annotated[float, msgspec.Meta(ge=0.0)]
Speed = Annotated[float, msgspec.Meta(ge=0.0, le=MAX_TARGET_SPEED_MPS)]
Angle = Annotated[float, msgspec.Meta(ge=-360.0, le=360.0)]
Seed = Annotated[int, msgspec.Meta(ge=0)]
Fraction = Annotated[float, msgspec.Meta(ge=0.0, le=0.5)]


class _Table(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """Immutable, keyword-only, unknown keys rejected."""


class RectRoomSpec(_Table, frozen=True):
    """An axis-aligned rectangular room (walls on the four sides)."""

    min_x_m: float = -3.0
    min_y_m: float = -3.0
    max_x_m: float = 3.0
    max_y_m: float = 3.0
    height_m: Positive = 1.0
    color: Color = (200, 200, 195)


class ChamberSpec(_Table, frozen=True):
    """The seed's circular chamber: one cylindrical wall."""

    x_m: float = 0.0
    y_m: float = 0.0
    radius_m: Positive = 2.5
    height_m: Positive = 0.6
    color: Color = (190, 190, 200)


class BoxSpec(_Table, frozen=True):
    """A box obstacle standing on the floor."""

    x_m: float
    y_m: float
    size_x_m: Positive
    size_y_m: Positive
    height_m: Positive = 0.5
    yaw_deg: Angle = 0.0
    color: Color = (140, 90, 60)


class RobotSpec(_Table, frozen=True):
    """A QBot2 in the world; its body is a disc of the driver's ``robot_radius_m``."""

    name: RobotId
    x_m: float = 0.0
    y_m: float = 0.0
    theta_deg: Angle = 0.0
    color: Color = (45, 45, 50)
    height_m: Positive = 0.45


class StaticMotion(_Table, frozen=True, tag_field="kind", tag="static"):
    """The ball lies still at (x, y)."""

    x_m: float = 0.0
    y_m: float = 0.0


class LineMotion(_Table, frozen=True, tag_field="kind", tag="line"):
    """Straight line from (x, y) along ``heading_deg``, bouncing off walls and boxes (mirror reflection)."""

    x_m: float = 0.0
    y_m: float = 0.0
    heading_deg: Angle = 0.0
    speed_mps: Speed = 0.3


class CircleMotion(_Table, frozen=True, tag_field="kind", tag="circle"):
    """Constant speed on a circle around (x, y); counter-clockwise unless ``clockwise``."""

    x_m: float = 0.0
    y_m: float = 0.0
    radius_m: Positive = 0.6
    speed_mps: Speed = 0.3
    phase_deg: Angle = 0.0
    clockwise: bool = False


class Figure8Motion(_Table, frozen=True, tag_field="kind", tag="figure8"):
    """A figure-8 around (x, y): x = A·sin φ, y = B·sin 2φ, φ advancing so the peak speed is ``speed_mps``."""

    x_m: float = 0.0
    y_m: float = 0.0
    half_width_m: Positive = 1.0
    half_height_m: Positive = 0.5
    speed_mps: Speed = 0.3


class RandomWalkMotion(_Table, frozen=True, tag_field="kind", tag="random_walk"):
    """Seeded random walk: constant speed, heading diffusing, reflected at the room's edges."""

    x_m: float = 0.0
    y_m: float = 0.0
    speed_mps: Speed = 0.3
    turn_std_radps: NonNegative = 1.0
    """Standard deviation of the heading's random turn rate (rad/s, white noise, 0.1 s steps)."""
    margin_m: NonNegative = 0.2
    """Distance the ball's surface keeps from the walls."""
    seed: Seed = 0


Motion = StaticMotion | LineMotion | CircleMotion | Figure8Motion | RandomWalkMotion


class TargetSpec(_Table, frozen=True):
    """The ball the fleet hunts: a solid-colour sphere lying on the floor."""

    color: Color = (235, 205, 30)
    diameter_m: Annotated[float, msgspec.Meta(gt=0.02, le=1.0)] = 0.24
    motion: Motion = msgspec.field(default_factory=StaticMotion)


class DistractorSpec(_Table, frozen=True):
    """A static sphere of another colour (a decoy for the colour detector; also an obstacle)."""

    x_m: float
    y_m: float
    diameter_m: Annotated[float, msgspec.Meta(gt=0.02, le=1.0)] = 0.24
    color: Color = (40, 90, 220)


class LightStep(_Table, frozen=True):
    """From ``t_s`` on, the light's level is ``level`` (1.0 = the lab's usual)."""

    t_s: NonNegative
    level: Annotated[float, msgspec.Meta(ge=0.0, le=4.0)]


class NoiseSpec(_Table, frozen=True):
    """Seeded imperfections; all zero = ideal kinematics and perfect odometry."""

    speed_noise_std: Fraction = 0.0
    """Multiplicative Gaussian noise on each wheel's achieved speed."""
    slip_fraction: Fraction = 0.0
    """Mean fraction of wheel motion lost to slip (the encoders do not see it)."""
    odom_noise_std: Fraction = 0.0
    """Multiplicative Gaussian noise on the encoder-measured wheel speeds (odometry drift)."""
    odom_wheel_base_error: Fraction = 0.0
    """Relative error of the wheel base the odometry assumes (systematic heading drift)."""
    gyro_weight: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] = 0.0
    """Share of each heading step taken from the base's gyro instead of the encoders, as the
    QBot2 driver's odometry blends them (0.98 there; 0 = encoder-only heading).  The gyro sees
    the true rotation, slip included; its errors are the two below."""
    gyro_bias_std_dps: Annotated[float, msgspec.Meta(ge=0.0, le=10.0)] = 0.0
    """Per-robot constant gyro bias drawn from N(0, this), °/s (Yujin: "a couple of degrees a
    minute at worst" for a calibrated Kobuki, yujinrobot/kobuki#371)."""
    gyro_bias_max_dps: Annotated[float, msgspec.Meta(ge=0.0, le=10.0)] = 0.0
    """If > 0, each drawn gyro bias is clipped to ±this, °/s (0 = unbounded): a worst case to
    hold the Gaussian's tails to, e.g. Yujin's 2°/min = 0.0333 °/s."""
    gyro_scale_std: Fraction = 0.0
    """Per-robot gyro scale-factor error drawn from N(0, this) (0.0005 = 0.05 %)."""
    seed: Seed = 0


class BatterySpec(_Table, frozen=True):
    """A slowly draining pack: voltage falls with time and with wheel effort."""

    start_v: Annotated[float, msgspec.Meta(ge=12.0, le=17.0)] = 16.4
    idle_drain_v_per_h: NonNegative = 0.5
    motion_drain_v_per_h: NonNegative = 0.7
    """Extra drain at full speed on both wheels (scaled by mean |wheel speed| / max)."""


class SafetyEvent(_Table, frozen=True):
    """A scripted safety sensor event: ``kind`` on ``side`` of ``robot`` from ``t_s`` for ``duration_s``."""

    t_s: NonNegative
    robot: RobotId
    kind: Literal["wheel_drop", "cliff"]
    side: Literal["left", "center", "right"] = "center"
    duration_s: Positive = 1.0


class CliffSpec(_Table, frozen=True):
    """A drop in the floor (stairs, a hole): an axis-aligned rectangle the cliff sensors see.

    Not an obstacle — a robot can drive over its edge; the front cliff sensors fire first, and a
    wheel that is over it reports a wheel drop.
    """

    x_m: float
    y_m: float
    size_x_m: Positive
    size_y_m: Positive

    def contains(self, x_m: float, y_m: float) -> bool:
        return abs(x_m - self.x_m) <= self.size_x_m / 2 and abs(y_m - self.y_m) <= self.size_y_m / 2


class Scenario(_Table, frozen=True):
    """A whole fake world."""

    name: str = ""
    description: str = ""
    room: RectRoomSpec | None = None
    chamber: ChamberSpec | None = None
    boxes: tuple[BoxSpec, ...] = ()
    robots: tuple[RobotSpec, ...] = ()
    target: TargetSpec = msgspec.field(default_factory=TargetSpec)
    distractors: tuple[DistractorSpec, ...] = ()
    lighting: tuple[LightStep, ...] = ()
    noise: NoiseSpec = msgspec.field(default_factory=NoiseSpec)
    battery: BatterySpec = msgspec.field(default_factory=BatterySpec)
    events: tuple[SafetyEvent, ...] = ()
    cliffs: tuple[CliffSpec, ...] = ()
    floor_color: Color = (120, 110, 100)

    def robot(self, name: str) -> RobotSpec:
        """The robot called ``name``; ``KeyError`` with the known names otherwise."""
        for spec in self.robots:
            if spec.name == name:
                return spec
        known = ", ".join(r.name for r in self.robots) or "none"
        raise KeyError(f"robot {name!r} is not in scenario {self.name or '(unnamed)'} (robots: {known})")

    def light_level(self, t_s: float) -> float:
        """The lighting level in force at ``t_s`` (piecewise constant; 1.0 before the first step)."""
        level = 1.0
        for step in self.lighting:
            if step.t_s <= t_s:
                level = step.level
        return level

    def check(self, source: str, robot_radius_m: float = 0.175) -> Scenario:
        """Cross-field checks msgspec cannot express; returns self."""
        def fail(path: str, what: str) -> ConfigError:
            return ConfigError(f"{source}: {path}: {what}")

        if (self.room is None) == (self.chamber is None):
            raise fail("room", "expected exactly one of [room] or [chamber]")
        if self.room is not None:
            r = self.room
            if r.max_x_m - r.min_x_m < 1.0 or r.max_y_m - r.min_y_m < 1.0:
                raise fail("room", "expected max_x_m - min_x_m >= 1 and max_y_m - min_y_m >= 1")
        names = [spec.name for spec in self.robots]
        for i, spec in enumerate(self.robots):
            if names.index(spec.name) != i:
                raise fail(f"robots[{i}].name", f"duplicate robot name {spec.name!r}")
            if not self.inside(spec.x_m, spec.y_m, robot_radius_m):
                raise fail(f"robots[{i}]", f"start ({spec.x_m}, {spec.y_m}) is not inside the room")
            for j, other in enumerate(self.robots[:i]):
                gap = math.hypot(spec.x_m - other.x_m, spec.y_m - other.y_m)
                if gap < 2.0 * robot_radius_m:
                    raise fail(f"robots[{i}]", f"start ({spec.x_m}, {spec.y_m}) overlaps robots[{j}] "
                               f"({other.name}): centres {gap:.2f} m apart, two bases need {2.0 * robot_radius_m:.2f} m")
        for i, step in enumerate(self.lighting):
            if i and step.t_s < self.lighting[i - 1].t_s:
                raise fail(f"lighting[{i}].t_s", "expected the schedule sorted by t_s")
        for i, event in enumerate(self.events):
            if event.robot not in names:
                raise fail(f"events[{i}].robot", f"unknown robot {event.robot!r} (robots: {', '.join(names)})")
        for i, distractor in enumerate(self.distractors):
            if distractor.color == self.target.color:
                raise fail(f"distractors[{i}].color", "expected a colour different from the target's")
        self._check_motion(fail)
        return self

    def _check_motion(self, fail: Any) -> None:
        motion = self.target.motion
        radius = self.target.diameter_m / 2
        points: list[tuple[float, float]]
        if isinstance(motion, CircleMotion):
            points = [
                (motion.x_m + (motion.radius_m + radius) * math.cos(a), motion.y_m + (motion.radius_m + radius) * math.sin(a))
                for a in (k * math.pi / 8 for k in range(16))
            ]
        elif isinstance(motion, Figure8Motion):
            a, b = motion.half_width_m, motion.half_height_m
            points = [(motion.x_m + sx * (a + radius), motion.y_m + sy * (b + radius)) for sx in (-1, 1) for sy in (-1, 1)]
        elif isinstance(motion, RandomWalkMotion):
            points = [(motion.x_m, motion.y_m)]
            radius += motion.margin_m
        else:
            points = [(motion.x_m, motion.y_m)]
        for x, y in points:
            if not self.inside(x, y, radius):
                raise fail("target.motion", f"the {motion.__struct_config__.tag} path leaves the room (at {x:.2f}, {y:.2f})")

    def inside(self, x_m: float, y_m: float, radius_m: float) -> bool:
        """Is a disc of ``radius_m`` at (x, y) fully inside the walls?"""
        if self.room is not None:
            r = self.room
            return (
                r.min_x_m + radius_m <= x_m <= r.max_x_m - radius_m
                and r.min_y_m + radius_m <= y_m <= r.max_y_m - radius_m
            )
        assert self.chamber is not None
        c = self.chamber
        return math.hypot(x_m - c.x_m, y_m - c.y_m) + radius_m <= c.radius_m

    def bounds(self) -> tuple[float, float, float, float]:
        """(min_x, min_y, max_x, max_y) of the walls."""
        if self.room is not None:
            return self.room.min_x_m, self.room.min_y_m, self.room.max_x_m, self.room.max_y_m
        assert self.chamber is not None
        c = self.chamber
        return c.x_m - c.radius_m, c.y_m - c.radius_m, c.x_m + c.radius_m, c.y_m + c.radius_m


SCENARIO_DIR = defaults.packaged_scenario_dir()
"""The packaged scenarios: ``config/scenarios/`` of the repository."""


def default_scenario_path() -> Path:
    """The scenario used when ``[fake] scenario`` is "": ``config/scenarios/demo.toml``."""
    return SCENARIO_DIR / "demo.toml"


def resolve_scenario_path(text: str | Path) -> Path:
    """A scenario path: "" = default; a bare name such as ``chamber`` = ``config/scenarios/chamber.toml``."""
    text = str(text)
    if not text:
        return default_scenario_path()
    path = Path(text)
    if not path.exists() and "/" not in text:
        candidate = SCENARIO_DIR / (text if text.endswith(".toml") else f"{text}.toml")
        if candidate.exists():
            return candidate
    return path


def load_scenario(
    path: Path | str = "",
    overrides: Iterable[tuple[str, Any]] = (),
    robot_radius_m: float = 0.175,
) -> Scenario:
    """Read and validate a scenario file; errors are ``ConfigError`` naming file + key path."""
    resolved = resolve_scenario_path(path)
    return load_struct(resolved, Scenario, overrides).check(str(resolved), robot_radius_m)
