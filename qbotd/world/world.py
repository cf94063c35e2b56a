"""The fake world's physics: robots, walls, boxes, the scripted ball, light, battery and sensors.

A :class:`World` is pure simulation — no asyncio, no sockets, no wall clock.  ``advance_to(t_s)``
integrates in fixed substeps (5 ms by default) from the world's current time, so the result depends
only on the commands and the times they were given, never on how often the caller advances (one
call to 10 s or 2000 calls of 5 ms give the same poses bit for bit).  Per substep, for every robot:

1. the command watchdog zeroes the wheel command when none arrived for ``command_timeout_s``;
2. :class:`~qbotd.world.kinematics.DiffDrive` ramps, saturates and integrates the wheels exactly;
3. odometry integrates the encoder-measured wheel speeds (seeded measurement noise and a wheel-base
   error; actuator noise and slip move the true pose but are invisible to the encoders — drift),
   its heading optionally blended with a gyro's (true rotation with a per-robot bias and scale
   error), as the QBot2 driver does;
4. the battery drains with time and wheel effort.

Then collisions are resolved (robots pushed out of walls, boxes, the ball, distractors and each
other — nothing passes through) and contacts are detected with hysteresis: a new contact is an
event (time, kind, robot, other) and a counter, and the contact's direction presses the left,
centre or right bumper.  Scripted wheel-drop and cliff events come from the scenario.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import msgspec
import numpy as np
import numpy.typing as npt

from qbotd.codecs.kobuki import battery_percent
from qbotd.core.camera import CameraMount
from qbotd.core.geometry import Pose2D, wrap_angle
from qbotd.core.kinematics import integrate_arc, wheels_to_body
from qbotd.core.robot import BatteryState, DriverLimits, Odometry, SafetyState
from qbotd.world.collisions import Contact, bumper_side, disc_box, disc_chamber, disc_disc, disc_room
from qbotd.world.kinematics import ActuatorNoise, DiffDrive
from qbotd.world.scenario import RobotSpec, Scenario, load_scenario
from qbotd.world.scene import Box, CameraPose, CircularChamber, Cylinder, Lighting, RectRoom, Scene, Sphere
from qbotd.world.target import TargetPath, TargetState

SUBSTEP_S = 0.005
CONTACT_ON_M = 0.001
"""A gap below 1 mm counts as touching (the bumper's travel)."""
CONTACT_OFF_M = 0.004
"""A contact ends only when the gap exceeds 4 mm (hysteresis against chatter)."""
RESOLVE_PASSES = 4
MAX_EVENTS = 1000
CLIFF_SENSOR_RADIUS_M = 0.15
"""Kobuki's three cliff sensors look down just inside the shell's front edge…"""
CLIFF_SENSOR_BEARINGS = (("left", math.radians(45.0)), ("center", 0.0), ("right", math.radians(-45.0)))
"""…at 45° left, straight ahead and 45° right."""
_BROAD_MIN_ROBOTS = 8
"""Up to this many robots the pair broad phase is a per-pair test in floats (numpy's overhead
costs more)."""
_ODOM_BLOCK = 512
"""Encoder noise values drawn per block (even: two per substep)."""
_BROAD_MARGIN_M = 1e-6
"""Slack of the broad phases over the hysteresis distance (rounding of the squared test)."""

_Contacts = tuple[
    dict[str, list[tuple[str, str, Contact]]],
    list[tuple[str, "_Robot", str, "_Robot", Contact]],
]


@dataclass(frozen=True, slots=True)
class WorldEvent:
    """Something that happened: a collision starting, a watchdog stop, a scripted safety event."""

    t_s: float
    kind: str
    """``robot_robot``, ``robot_wall``, ``robot_box``, ``robot_target``, ``robot_distractor``,
    ``watchdog``, ``wheel_drop`` or ``cliff``."""
    robot: str
    other: str = ""

    def as_dict(self) -> dict[str, object]:
        return {"t_s": self.t_s, "kind": self.kind, "robot": self.robot, "other": self.other}


@dataclass(frozen=True, slots=True)
class RobotSnapshot:
    """Everything a driver reads about one robot at one instant."""

    pose: Pose2D
    """True pose (world frame) — for tests, telemetry and the scene, not for the robot's own use."""
    odometry: Odometry
    safety: SafetyState
    battery: BatteryState
    command_left_mps: float
    command_right_mps: float
    wheel_left_mps: float
    wheel_right_mps: float


@dataclass(slots=True)
class _Robot:
    spec: RobotSpec
    drive: DiffDrive
    odom_pose: Pose2D
    odom_rng: np.random.Generator
    odom_linear_mps: float = 0.0
    odom_angular_radps: float = 0.0
    odom_gains: list[float] = field(default_factory=list)
    """Encoder gain noise drawn ahead in blocks (the same stream, consumed two per substep)."""
    gyro_bias_radps: float = 0.0
    gyro_scale: float = 1.0
    gyro_theta_rad: float = 0.0
    """The true heading the gyro last integrated from."""
    last_command_s: float = -math.inf
    watchdog_stopped: bool = True
    battery_v: float = 16.4
    charging: bool = False
    """On the docking station's contacts (the pack charges)."""
    contacts: dict[str, tuple[str, Contact]] = field(default_factory=dict)
    """Active contacts: other's key → (event kind, contact)."""
    present: bool = True
    over_cliff: set[str] = field(default_factory=set)
    """Cliff/wheel-drop sensors over a cliff region after the last substep."""
    """False while parked: not simulated, not collidable, not in any scene."""


class World:
    """One simulated world shared by every robot in it."""

    def __init__(
        self,
        scenario: Scenario,
        limits: DriverLimits | Mapping[str, DriverLimits] = DriverLimits(),
        seed: int = 0,
        substep_s: float = SUBSTEP_S,
    ) -> None:
        if not substep_s > 0.0:
            raise ValueError(f"substep_s must be > 0, got {substep_s}")
        self.scenario = scenario
        self.substep_s = substep_s
        self.seed = seed
        self._steps = 0
        self.target_path = TargetPath(scenario)
        self._target = self.target_path.state(0.0)
        self.events: deque[WorldEvent] = deque(maxlen=MAX_EVENTS)
        self.counters: Counter[str] = Counter()
        self.max_penetration_m = 0.0
        self._version = 0
        """Bumped by everything that changes what a camera sees (substeps, teleports, parking)."""
        self._scene_cache: tuple[int, Scene] | None = None
        self._pairs_cache: dict[int, tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]] = {}
        """Deepest overlap seen before resolution (a substep's worth of motion at most)."""
        self._room = RectRoom(**msgspec.structs.asdict(scenario.room)) if scenario.room else None
        self._chamber = (
            CircularChamber(**msgspec.structs.asdict(scenario.chamber)) if scenario.chamber else None
        )
        self._boxes = tuple(
            Box(b.x_m, b.y_m, b.size_x_m, b.size_y_m, b.height_m, b.color, math.radians(b.yaw_deg))
            for b in scenario.boxes
        )
        self._distractors = tuple(
            Sphere(d.x_m, d.y_m, d.diameter_m / 2, d.diameter_m / 2, d.color) for d in scenario.distractors
        )
        actuator = ActuatorNoise(scenario.noise.speed_noise_std, scenario.noise.slip_fraction)
        self._robots: dict[str, _Robot] = {}
        for index, spec in enumerate(scenario.robots):
            robot_limits = limits.get(spec.name, DriverLimits()) if isinstance(limits, Mapping) else limits
            drive_seed, odom_seed = np.random.SeedSequence([scenario.noise.seed, seed, index]).generate_state(2)
            pose = Pose2D(spec.x_m, spec.y_m, wrap_angle(math.radians(spec.theta_deg)))
            # The gyro's errors come from their own stream: the encoder noise stays what it was.
            bias, scale = np.random.default_rng([int(odom_seed), 0x6C0]).normal(0.0, 1.0, 2)
            bias_dps = scenario.noise.gyro_bias_std_dps * float(bias)
            if scenario.noise.gyro_bias_max_dps > 0.0:
                bias_dps = max(-scenario.noise.gyro_bias_max_dps, min(scenario.noise.gyro_bias_max_dps, bias_dps))
            self._robots[spec.name] = _Robot(
                spec=spec,
                drive=DiffDrive(robot_limits, pose, actuator, int(drive_seed)),
                odom_pose=pose,
                odom_rng=np.random.default_rng(int(odom_seed)),
                battery_v=scenario.battery.start_v,
                gyro_bias_radps=math.radians(bias_dps),
                gyro_scale=1.0 + scenario.noise.gyro_scale_std * float(scale),
                gyro_theta_rad=pose.theta_rad,
            )

    @classmethod
    def from_file(cls, path: Path | str = "", seed: int = 0, limits: DriverLimits = DriverLimits()) -> World:
        """Load a scenario (``""`` = the default demo) and build its world."""
        return cls(load_scenario(path, robot_radius_m=limits.robot_radius_m), limits, seed)

    # -- time --------------------------------------------------------------------------------

    @property
    def time_s(self) -> float:
        """World time, seconds since the scenario started (a multiple of ``substep_s``)."""
        return self._steps * self.substep_s

    def advance_to(self, t_s: float) -> float:
        """Integrate whole substeps up to ``t_s`` (never backwards); returns the new world time."""
        target_steps = math.floor(t_s / self.substep_s + 1e-9)
        while self._steps < target_steps:
            self._substep()
        return self.time_s

    def advance_by(self, dt_s: float) -> float:
        """Advance ``dt_s`` seconds from now (lock-step servers, tests)."""
        return self.advance_to(self.time_s + dt_s)

    # -- commands ----------------------------------------------------------------------------

    @property
    def robot_names(self) -> tuple[str, ...]:
        return tuple(self._robots)

    def _robot(self, name: str) -> _Robot:
        try:
            return self._robots[name]
        except KeyError:
            raise KeyError(self.scenario.robot(name)) from None  # raises with the known names

    def limits(self, name: str) -> DriverLimits:
        return self._robot(name).drive.limits

    def set_limits(self, name: str, limits: DriverLimits) -> None:
        """Give robot ``name`` its driver's limits (wheel base, speeds, watchdog timeout)."""
        self._robot(name).drive.limits = limits
        self._version += 1

    def command_wheels(self, name: str, left_mps: float, right_mps: float) -> None:
        """Command wheel rim speeds from now on (saturated keeping curvature); feeds the watchdog."""
        robot = self._robot(name)
        robot.drive.command_wheels(left_mps, right_mps)
        robot.last_command_s = self.time_s
        robot.watchdog_stopped = False

    def command_velocity(self, name: str, linear_mps: float, angular_radps: float) -> None:
        """Command body velocity (ω capped to the angular limit, then wheels saturated)."""
        robot = self._robot(name)
        robot.drive.command_body(linear_mps, angular_radps)
        robot.last_command_s = self.time_s
        robot.watchdog_stopped = False

    def stop(self, name: str) -> None:
        """Zero the command and the wheels at once (the base brakes; no ramp)."""
        robot = self._robot(name)
        robot.drive.command_wheels(0.0, 0.0)
        robot.drive.wheels = type(robot.drive.wheels)()
        robot.last_command_s = self.time_s

    def place(self, name: str, pose: Pose2D) -> None:
        """Teleport a robot (tests, scenario set-up); wheels stop, odometry follows."""
        robot = self._robot(name)
        robot.drive.teleport(pose)
        self._version += 1
        robot.odom_pose = pose
        robot.gyro_theta_rad = pose.theta_rad
        robot.contacts.clear()

    def park(self, name: str) -> None:
        """Take a robot out of the world (a killed robot in a sim): wheels stop, it is neither
        simulated, collided with nor seen until :meth:`unpark`.  Its pose is kept."""
        robot = self._robot(name)
        self.stop(name)
        robot.present = False
        self._version += 1
        robot.contacts.clear()
        for other in self._robots.values():
            other.contacts.pop(f"robot:{name}", None)

    def unpark(self, name: str, pose: Pose2D | None = None) -> None:
        """Put a parked robot back (at ``pose``, default where it was parked)."""
        robot = self._robot(name)
        if pose is not None:
            self.place(name, pose)
        robot.present = True
        self._version += 1
        robot.last_command_s = self.time_s

    def present(self, name: str) -> bool:
        return self._robot(name).present

    # -- reading -----------------------------------------------------------------------------

    def pose(self, name: str) -> Pose2D:
        """True pose of robot ``name``."""
        return self._robot(name).drive.pose

    def target(self) -> TargetState:
        return self._target

    def odometry(self, name: str) -> Odometry:
        robot = self._robot(name)
        return Odometry(self.time_s, robot.odom_pose, robot.odom_linear_mps, robot.odom_angular_radps, "world")

    def safety(self, name: str) -> SafetyState:
        robot = self._robot(name)
        t = self.time_s
        flags: dict[str, bool] = {}
        for _, contact in robot.contacts.values():
            side = bumper_side(robot.drive.pose, contact)
            if side is not None:
                flags[f"bumper_{side}"] = True
        flags.update(self._cliff_flags(robot))
        for event in self.scenario.events:
            if event.robot == name and event.t_s <= t < event.t_s + event.duration_s:
                if event.kind == "cliff":
                    flags[f"cliff_{event.side}"] = True
                else:
                    for side in ("left", "right") if event.side == "center" else (event.side,):
                        flags[f"wheel_drop_{side}"] = True
        return SafetyState(stamp_s=t, **flags)

    def _cliff_flags(self, robot: _Robot) -> dict[str, bool]:
        """Cliff sensors and wheel drops from the scenario's cliff regions, at the true pose."""
        if not self.scenario.cliffs:
            return {}
        pose = robot.drive.pose
        points = [
            (f"cliff_{side}", CLIFF_SENSOR_RADIUS_M * math.cos(a), CLIFF_SENSOR_RADIUS_M * math.sin(a))
            for side, a in CLIFF_SENSOR_BEARINGS
        ]
        half = robot.drive.limits.wheel_base_m / 2
        points += [("wheel_drop_left", 0.0, half), ("wheel_drop_right", 0.0, -half)]
        flags = {}
        for key, bx, by in points:
            x, y = pose.to_world(bx, by)
            if any(cliff.contains(x, y) for cliff in self.scenario.cliffs):
                flags[key] = True
        return flags

    def battery(self, name: str) -> BatteryState:
        robot = self._robot(name)
        voltage = robot.battery_v
        if robot.charging:
            return BatteryState(voltage, battery_percent(voltage), True, "dock_charging")
        return BatteryState(voltage, battery_percent(voltage))

    def set_battery(self, name: str, voltage_v: float) -> None:
        """Put ``voltage_v`` in the robot's pack (a test or a scenario step swapping batteries)."""
        if not 12.0 <= voltage_v <= 17.0:
            raise ValueError(f"battery voltage must be in [12, 17] V, got {voltage_v}")
        self._robot(name).battery_v = voltage_v

    def snapshot(self, name: str) -> RobotSnapshot:
        robot = self._robot(name)
        drive = robot.drive
        return RobotSnapshot(
            drive.pose,
            self.odometry(name),
            self.safety(name),
            self.battery(name),
            drive.command.left_mps,
            drive.command.right_mps,
            drive.wheels.left_mps,
            drive.wheels.right_mps,
        )

    def scene(self, for_robot: str | None = None) -> Scene:
        """What a camera sees now; ``for_robot``'s own body is left out.

        The whole scene is built once per world state (every robot's camera in a substep shares
        it); each call only leaves out the asking robot's own cylinder.
        """
        full = self._scene_cache
        if full is None or full[0] != self._version:
            full = self._scene_cache = (self._version, self._build_scene())
        scene = full[1]
        if for_robot is None or for_robot not in self._robots:
            return scene
        return scene.without(for_robot)

    def _build_scene(self) -> Scene:
        r = self.target_path.radius_m
        target = Sphere(self._target.x_m, self._target.y_m, r, r, self.scenario.target.color, True)
        cylinders = tuple(
            Cylinder(
                rob.drive.pose.x_m,
                rob.drive.pose.y_m,
                rob.drive.limits.robot_radius_m,
                rob.spec.height_m,
                rob.spec.color,
                name,
            )
            for name, rob in self._robots.items()
            if rob.present
        )
        return Scene(
            (target, *self._distractors),
            cylinders,
            self._boxes,
            self._room,
            self._chamber,
            self.scenario.floor_color,
            Lighting(level=self.scenario.light_level(self.time_s)),
            self.time_s,
        )

    def camera_pose(self, name: str, mount: CameraMount) -> CameraPose:
        """The camera of robot ``name`` with ``mount``, at the robot's true pose."""
        return CameraPose.on(self.pose(name), mount)

    def summary(self) -> dict[str, object]:
        """JSON-ready counters for the CLI and tests."""
        return {
            "t_s": self.time_s,
            "collisions": dict(self.counters),
            "max_penetration_m": self.max_penetration_m,
            "robots": {name: self.pose(name).as_dict() for name in self._robots},
        }

    # -- physics -----------------------------------------------------------------------------

    def _record(self, kind: str, robot: str, other: str = "") -> None:
        self.events.append(WorldEvent(self.time_s, kind, robot, other))
        self.counters[kind] += 1

    def _substep(self) -> None:
        dt = self.substep_s
        t_now = self.time_s
        self._steps += 1
        self._version += 1
        t_next = self.time_s
        self._target = self.target_path.state(t_next)
        for name, robot in self._robots.items():
            if not robot.present:
                continue
            drive = robot.drive
            if not robot.watchdog_stopped and t_now - robot.last_command_s >= drive.limits.command_timeout_s - 1e-9:
                drive.command_wheels(0.0, 0.0)
                robot.watchdog_stopped = True
                self._record("watchdog", name)
            drive.step(dt)
            self._integrate_odometry(robot, dt)
            battery = self.scenario.battery
            effort = 0.5 * (abs(drive.wheels.left_mps) + abs(drive.wheels.right_mps)) / drive.limits.max_wheel_speed_mps
            robot.battery_v -= (battery.idle_drain_v_per_h + battery.motion_drain_v_per_h * effort) * dt / 3600.0
        self._detect(self._resolve())
        for event in self.scenario.events:
            if t_now <= event.t_s < t_next:
                self._record(event.kind, event.robot, event.side)
        if self.scenario.cliffs:
            for name, robot in self._robots.items():
                over = set(self._cliff_flags(robot)) if robot.present else set()
                for key in sorted(over - robot.over_cliff):
                    kind, side = key.rsplit("_", 1)
                    self._record(kind, name, side)
                robot.over_cliff = over

    def _integrate_odometry(self, robot: _Robot, dt: float) -> None:
        noise = self.scenario.noise
        left, right = robot.drive.wheels.left_mps, robot.drive.wheels.right_mps
        if noise.odom_noise_std > 0.0:
            if not robot.odom_gains:
                # Drawn in blocks: a Generator gives the same values for one call of size 2k as
                # for k calls of size 2, and nothing else draws from this stream.
                robot.odom_gains = (1.0 + robot.odom_rng.normal(0.0, noise.odom_noise_std, _ODOM_BLOCK)).tolist()[::-1]
            left, right = left * robot.odom_gains.pop(), right * robot.odom_gains.pop()
        base = robot.drive.limits.wheel_base_m * (1.0 + noise.odom_wheel_base_error)
        linear, angular = wheels_to_body(left, right, base)
        if noise.gyro_weight > 0.0:
            true_theta = robot.drive.pose.theta_rad
            gyro_rate = robot.gyro_scale * wrap_angle(true_theta - robot.gyro_theta_rad) / dt + robot.gyro_bias_radps
            robot.gyro_theta_rad = true_theta
            angular = noise.gyro_weight * gyro_rate + (1.0 - noise.gyro_weight) * angular
        robot.odom_linear_mps, robot.odom_angular_radps = linear, angular
        robot.odom_pose = integrate_arc(robot.odom_pose, linear, angular, dt)

    def _static_contacts(self, robot: _Robot) -> list[tuple[str, str, Contact]]:
        """(key, kind, contact) against everything that does not move in response."""
        pose, radius = robot.drive.pose, robot.drive.limits.robot_radius_m
        out: list[tuple[str, str, Contact]] = []
        if self._room is not None and self._near_room_wall(robot):
            out.extend((key, "robot_wall", c) for key, c in disc_room(pose.x_m, pose.y_m, radius, self._room))
        if self._chamber is not None:
            out.append(("wall", "robot_wall", disc_chamber(pose.x_m, pose.y_m, radius, self._chamber)))
        for i, box in enumerate(self._boxes):
            out.append((f"box{i}", "robot_box", disc_box(pose.x_m, pose.y_m, radius, box)))
        t = self._target
        if self._disc_may_matter(robot, "target", t.x_m, t.y_m, self.target_path.radius_m):
            out.append(("target", "robot_target", disc_disc(pose.x_m, pose.y_m, radius, t.x_m, t.y_m, self.target_path.radius_m)))
        for i, sphere in enumerate(self._distractors):
            if self._disc_may_matter(robot, f"distractor{i}", sphere.x_m, sphere.y_m, sphere.radius_m):
                out.append((f"distractor{i}", "robot_distractor", disc_disc(pose.x_m, pose.y_m, radius, sphere.x_m, sphere.y_m, sphere.radius_m)))
        return out

    @staticmethod
    def _disc_may_matter(robot: _Robot, key: str, x_m: float, y_m: float, radius_m: float) -> bool:
        """Whether a disc is within the contact-release gap (plus rounding margin) or in contact:
        otherwise its contact would change nothing (no push, no contact to start or end)."""
        pose = robot.drive.pose
        dx, dy = pose.x_m - x_m, pose.y_m - y_m
        reach = robot.drive.limits.robot_radius_m + radius_m + CONTACT_OFF_M + _BROAD_MARGIN_M
        return dx * dx + dy * dy < reach * reach or key in robot.contacts

    def _near_room_wall(self, robot: _Robot) -> bool:
        """Whether any room wall is within the contact-release gap or in contact: otherwise its
        four contacts would change nothing (no push, no contact to start or end)."""
        room = self._room
        assert room is not None
        pose = robot.drive.pose
        gap = min(pose.x_m - room.min_x_m, room.max_x_m - pose.x_m, pose.y_m - room.min_y_m, room.max_y_m - pose.y_m)
        if gap - robot.drive.limits.robot_radius_m <= CONTACT_OFF_M + _BROAD_MARGIN_M:
            return True
        return any(key.startswith("wall_") for key in robot.contacts)

    def _pair_contacts(self) -> list[tuple[str, _Robot, str, _Robot, Contact]]:
        """Exact contacts of every robot pair that can matter this substep, in pair order.

        A broad phase (per pair up to ``_BROAD_MIN_ROBOTS`` robots, over all pairs at once with
        numpy beyond) keeps the pairs whose gap is below the hysteresis release distance (plus a
        margin for rounding) and the pairs with an active contact on either side; every other
        pair has a gap over ``CONTACT_OFF_M``, so resolving and detecting it would change nothing.  Kept pairs get the exact ``disc_disc``.
        """
        items = [(name, robot) for name, robot in self._robots.items() if robot.present]
        n = len(items)
        if n <= _BROAD_MIN_ROBOTS:
            return [
                self._pair(a, b)
                for i, a in enumerate(items)
                for b in items[i + 1 :]
                if self._disc_may_matter(a[1], f"robot:{b[0]}", b[1].drive.pose.x_m, b[1].drive.pose.y_m, b[1].drive.limits.robot_radius_m)
                or f"robot:{a[0]}" in b[1].contacts
            ]
        ii, jj = self._pair_index(n)
        xs = np.fromiter((r.drive.pose.x_m for _, r in items), np.float64, n)
        ys = np.fromiter((r.drive.pose.y_m for _, r in items), np.float64, n)
        rs = np.fromiter((r.drive.limits.robot_radius_m for _, r in items), np.float64, n)
        dx, dy = xs[ii] - xs[jj], ys[ii] - ys[jj]
        reach = rs[ii] + rs[jj] + (CONTACT_OFF_M + _BROAD_MARGIN_M)
        near = dx * dx + dy * dy < reach * reach
        index = {name: k for k, (name, _) in enumerate(items)}
        for k, (_, robot) in enumerate(items):
            for key in robot.contacts:
                if key.startswith("robot:") and (other := index.get(key[6:])) is not None:
                    a, b = (k, other) if k < other else (other, k)
                    near[a * n - a * (a + 1) // 2 + (b - a - 1)] = True
        rows, cols = ii.tolist(), jj.tolist()
        return [self._pair(items[rows[p]], items[cols[p]]) for p in np.flatnonzero(near).tolist()]

    @staticmethod
    def _pair(first: tuple[str, _Robot], second: tuple[str, _Robot]) -> tuple[str, _Robot, str, _Robot, Contact]:
        (na, a), (nb, b) = first, second
        pa, pb = a.drive.pose, b.drive.pose
        contact = disc_disc(pa.x_m, pa.y_m, a.drive.limits.robot_radius_m, pb.x_m, pb.y_m, b.drive.limits.robot_radius_m)
        return na, a, nb, b, contact

    def _pair_index(self, n: int) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
        """Row and column of every pair i < j of ``n`` robots, row-major (cached per ``n``)."""
        cached = self._pairs_cache.get(n)
        if cached is None:
            cached = self._pairs_cache[n] = np.triu_indices(n, 1)
        return cached

    def _contacts(self) -> _Contacts:
        static = {name: self._static_contacts(robot) for name, robot in self._robots.items() if robot.present}
        return static, self._pair_contacts()

    @staticmethod
    def _push(robot: _Robot, dx: float, dy: float) -> None:
        pose = robot.drive.pose
        robot.drive.pose = Pose2D(pose.x_m + dx, pose.y_m + dy, pose.theta_rad)

    def _resolve(self) -> _Contacts:
        """Push overlapping bodies apart (static obstacles take none of the push).

        Returns the contacts of the resolved configuration (reused by ``_detect``).
        """
        for _ in range(RESOLVE_PASSES):
            static, pairs = self._contacts()
            moved = False
            for name, contacts in static.items():
                robot = self._robots[name]
                for _, _, c in contacts:
                    if c.depth_m > 0.0:
                        self.max_penetration_m = max(self.max_penetration_m, c.depth_m)
                        self._push(robot, c.nx * c.depth_m, c.ny * c.depth_m)
                        moved = True
            for _, a, _, b, c in pairs:
                if c.depth_m > 0.0:
                    self.max_penetration_m = max(self.max_penetration_m, c.depth_m)
                    half = 0.5 * c.depth_m
                    self._push(a, c.nx * half, c.ny * half)
                    self._push(b, -c.nx * half, -c.ny * half)
                    moved = True
            if not moved:
                return static, pairs
        return self._contacts()

    def _touch(self, robot: _Robot, name: str, key: str, kind: str, other: str, contact: Contact) -> None:
        active = key in robot.contacts
        if contact.depth_m > -CONTACT_ON_M or (active and contact.depth_m > -CONTACT_OFF_M):
            if not active:
                self._record(kind, name, other)
            robot.contacts[key] = (kind, contact)
        elif active:
            del robot.contacts[key]

    def _detect(self, contacts: _Contacts) -> None:
        static, pairs = contacts
        for name, robot_contacts in static.items():
            robot = self._robots[name]
            for key, kind, contact in robot_contacts:
                self._touch(robot, name, key, kind, key, contact)
        for na, a, nb, b, c in pairs:
            self._touch(a, na, f"robot:{nb}", "robot_robot", nb, c)
            # The same contact seen from b: normal reversed; counted once (from a).
            if f"robot:{nb}" in a.contacts:
                b.contacts[f"robot:{na}"] = ("robot_robot", Contact(c.depth_m, -c.nx, -c.ny))
            else:
                b.contacts.pop(f"robot:{na}", None)
