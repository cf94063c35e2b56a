"""A rendering-free multi-robot simulation: N robots, one shared World, the fleet's own code.

Each simulated robot runs exactly what a daemon runs for the fleet: its own target observations
(a geometric sensor on the world's scene, seeded noise), :class:`FleetKnowledge` (peers + the
shared Kalman filter), :class:`FleetController` (law → safety QP → unicycle) — and talks to the
others only through encoded mesh messages (:func:`~qbotd.mesh.schema.encode` → each receiver's
:class:`~qbotd.mesh.schema.Inbox`) delivered after a latency.  Time is simulated: a discrete-event
loop over camera frames (30 Hz), control steps (50 Hz) and mesh publications (20 Hz), each robot
with its own phase, the world advanced to every event's time.  Nothing waits on a wall clock, so
it runs as fast as the CPU allows.

Robots can be killed and restarted at given times (``kills``): a killed robot stops publishing and
is carried off the floor, as if picked up; restarted, it is put back where it was and starts again
with a fresh boot id and an empty filter.  Metrics (true poses, true target) are sampled at 10 Hz.
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import msgspec
import numpy as np

from qbotd.behaviors.encircle import spacing_errors_rad
from qbotd.behaviors.fleet_modes import FleetController, FleetInputs, FleetKind, FleetSettings
from qbotd.behaviors.formation import offsets
from qbotd.core.camera import CameraIntrinsics, CameraMount
from qbotd.core.geometry import Pose2D, wrap_angle
from qbotd.core.observation import TargetObservation
from qbotd.core.robot import DriverLimits
from qbotd.fleet.knowledge import FleetKnowledge, JointSettings, report_of_estimate
from qbotd.mesh.node import LocalState, make_state
from qbotd.mesh.schema import Inbox, State, encode
from qbotd.world.scenario import RobotSpec, Scenario, load_scenario
from qbotd.world.scene import CameraPose, Scene
from qbotd.world.sensor import GeometricSensor, SensorNoise
from qbotd.world.world import World

Behavior = Literal["encircle", "formation", "follow"]
ObserveFn = Callable[[Scene, CameraPose, float], TargetObservation]


@dataclass(frozen=True, slots=True)
class Kill:
    """Take ``robot`` off at ``at_s``; bring it back at ``back_s`` (``inf`` = never)."""

    robot: str
    at_s: float
    back_s: float = math.inf


@dataclass(frozen=True, slots=True)
class SimOptions:
    behavior: Behavior = "encircle"
    robots: int = 3
    duration_s: float = 40.0
    settle_s: float = 20.0
    seed: int = 0
    scenario: str = ""
    control_hz: float = 50.0
    camera_hz: float = 30.0
    mesh_hz: float = 20.0
    mesh_latency_s: float = 0.002
    peer_timeout_s: float = 1.0
    sample_hz: float = 10.0
    kills: tuple[Kill, ...] = ()
    vision_noise: bool = True
    world_substep_s: float = 0.01
    """The world's integration step (exact arcs; contacts checked per step)."""
    render: bool = False
    """Render every camera frame (synthetic Kinect) and run the real vision pipeline on it."""
    joint: JointSettings = JointSettings()
    """Odometry errors estimated with the target (``[estimation]`` of fleet.toml)."""


@dataclass(slots=True)
class _Agent:
    name: str
    knowledge: FleetKnowledge
    controller: FleetController
    inbox: Inbox
    observe: ObserveFn
    boot: int = 0
    seq: int = 0
    alive: bool = True
    last_obs: TargetObservation | None = None


@dataclass(slots=True)
class SimResult:
    behavior: str
    robots: int
    duration_s: float
    settle_s: float
    seed: int
    radius_error_rms_m: float = math.nan
    spacing_error_max_deg: float = math.nan
    min_separation_m: float = math.inf
    min_target_distance_m: float = math.inf
    collisions: int = 0
    collision_kinds: dict[str, int] = field(default_factory=dict)
    target_estimate_error_rms_m: float = math.nan
    realtime_factor: float = math.nan
    wall_s: float = 0.0
    mesh_dropped: int = 0
    messages: int = 0
    barrier_active_fraction: float = 0.0
    infeasible_steps: int = 0
    formation_error_rms_m: float = math.nan
    modes: dict[str, str] = field(default_factory=dict)
    """Each robot's mode at the end (daemon-based runs)."""
    spacing_trace: list[tuple[float, int, float]] = field(default_factory=list)
    """(t_s, robots alive, max spacing error deg) at every sample: for the kill/rejoin checks."""

    def as_dict(self) -> dict[str, object]:
        return {f: getattr(self, f) for f in self.__dataclass_fields__ if f != "spacing_trace"}


def start_poses(n: int, seed: int, room_half_m: float = 2.5, target: tuple[float, float] = (0.0, 0.0)) -> list[Pose2D]:
    """Seeded random start poses at least 0.7 m apart and 1.2 m from the target's start."""
    rng = np.random.default_rng([seed, n, 0x57A7])
    poses: list[Pose2D] = []
    half = max(room_half_m, 0.6 * math.sqrt(n) + 1.4)
    while len(poses) < n:
        x, y = (float(v) for v in rng.uniform(-half, half, 2))
        if math.hypot(x - target[0], y - target[1]) < 1.2:
            continue
        if any(math.hypot(x - p.x_m, y - p.y_m) < 0.7 for p in poses):
            continue
        poses.append(Pose2D(x, y, float(rng.uniform(-math.pi, math.pi))))
    return poses


def build_scenario(opts: SimOptions, limits: DriverLimits) -> Scenario:
    """The scenario file's world with ``opts.robots`` robots (seeded start poses unless the file's
    robots match in number and the seed is 0)."""
    base = load_scenario(opts.scenario, robot_radius_m=limits.robot_radius_m)
    if len(base.robots) == opts.robots and opts.seed == 0:
        robots = base.robots
    else:
        t = base.target.motion
        centre = (getattr(t, "x_m", 0.0), getattr(t, "y_m", 0.0))
        poses = start_poses(opts.robots, opts.seed, target=centre)
        robots = tuple(
            RobotSpec(name=f"qbot{i + 1}", x_m=p.x_m, y_m=p.y_m, theta_deg=math.degrees(p.theta_rad))
            for i, p in enumerate(poses)
        )
    room = base.room
    if room is not None:
        reach = max(max(abs(r.x_m), abs(r.y_m)) for r in robots) + 1.0
        if reach > room.max_x_m:
            room = msgspec.structs.replace(room, min_x_m=-reach, min_y_m=-reach, max_x_m=reach, max_y_m=reach)
    noise = msgspec.structs.replace(base.noise, seed=base.noise.seed + opts.seed)
    return msgspec.structs.replace(base, robots=robots, room=room, noise=noise)


def _rendered_vision(intrinsics: CameraIntrinsics, mount: CameraMount, seed: int, noisy: bool) -> ObserveFn:
    """Render the frame the robot's Kinect would see and run the vision pipeline on it."""
    from qbotd.core.robot import RgbdFrame
    from qbotd.perception.pipeline import VisionPipeline
    from qbotd.perception.settings import VisionSettings
    from qbotd.world.kinect_sensor import KinectNoise
    from qbotd.world.render import Renderer

    renderer = Renderer(intrinsics, None if noisy else KinectNoise.ideal(), seed)
    pipeline = VisionPipeline(VisionSettings(), intrinsics, mount)
    seq = 0

    def observe(scene: Scene, camera: CameraPose, stamp_s: float) -> TargetObservation:
        nonlocal seq
        seq += 1
        rgb, depth = renderer.render(scene, camera)
        return pipeline.process(RgbdFrame(rgb, depth, stamp_s, seq, intrinsics)).target

    return observe


def _geometric_sensor(intrinsics: CameraIntrinsics, mount: CameraMount, seed: int, noisy: bool) -> ObserveFn:
    """The renderer's rendering-free sensor: same detection rules and noise as vision on frames."""
    sensor = GeometricSensor(intrinsics, mount, SensorNoise() if noisy else SensorNoise.ideal(), seed)
    return sensor.observe


class FleetSim:
    """Build with options; :meth:`run` returns a :class:`SimResult`."""

    def __init__(
        self,
        opts: SimOptions,
        settings: FleetSettings = FleetSettings(),
        limits: DriverLimits = DriverLimits(),
        sensor_factory: Callable[[str, int], ObserveFn] | None = None,
    ) -> None:
        self.opts = opts
        self.settings = settings
        self.limits = limits
        self.scenario = build_scenario(opts, limits)
        self.world = World(self.scenario, limits, seed=opts.seed, substep_s=opts.world_substep_s)
        self.intrinsics = CameraIntrinsics()
        self.mount = CameraMount()
        sensor = _rendered_vision if opts.render else _geometric_sensor
        make = sensor_factory or (lambda name, seed: sensor(self.intrinsics, self.mount, seed, opts.vision_noise))
        kind: FleetKind = "formation" if opts.behavior == "formation" else "encircle"
        self.agents = {
            spec.name: _Agent(
                spec.name,
                FleetKnowledge(spec.name, opts.peer_timeout_s, joint=opts.joint, fleet_size=len(self.scenario.robots)),
                FleetController(kind, settings),
                Inbox(spec.name),
                make(spec.name, opts.seed * 1000 + i),
            )
            for i, spec in enumerate(self.scenario.robots)
        }
        self._wire = Inbox("")
        self._queue: list[tuple[float, int, str, str, bytes]] = []
        self._order = 0
        self._rng = np.random.default_rng([opts.seed, 0xF1EE7])
        self.result = SimResult(opts.behavior, opts.robots, opts.duration_s, opts.settle_s, opts.seed)
        self._radius_sq: list[float] = []
        self._est_sq: list[float] = []
        self._formation_sq: list[float] = []
        self._barrier_steps = 0
        self._control_steps = 0

    # -- events -------------------------------------------------------------------------------
    def _push(self, t: float, kind: str, who: str, payload: bytes = b"") -> None:
        self._order += 1
        heapq.heappush(self._queue, (t, self._order, kind, who, payload))

    def run(self) -> SimResult:
        o = self.opts
        start = time.perf_counter()
        for name in self.agents:
            phase = float(self._rng.uniform(0.0, 1.0))
            self._push(phase / o.camera_hz, "camera", name)
            self._push(phase / o.control_hz, "control", name)
            self._push(phase / o.mesh_hz, "publish", name)
        for k in o.kills:
            self._push(k.at_s, "kill", k.robot)
            if math.isfinite(k.back_s):
                self._push(k.back_s, "revive", k.robot)
        self._push(0.0, "sample", "")
        while self._queue:
            t, _, kind, who, payload = heapq.heappop(self._queue)
            if t > o.duration_s:
                break
            self.world.advance_to(t)
            getattr(self, f"_on_{kind}")(t, who, payload)
        wall = time.perf_counter() - start
        return self._finish(wall)

    def _on_camera(self, t: float, name: str, _: bytes) -> None:
        self._push(t + 1.0 / self.opts.camera_hz, "camera", name)
        agent = self.agents[name]
        if not agent.alive:
            return
        scene = self.world.scene(for_robot=name)
        obs = agent.observe(scene, self.world.camera_pose(name, self.mount), t)
        agent.last_obs = obs
        odom = self.world.odometry(name)
        agent.knowledge.observe(odom.pose, obs, odom.angular_radps)

    def _on_control(self, t: float, name: str, _: bytes) -> None:
        self._push(t + 1.0 / self.opts.control_hz, "control", name)
        agent = self.agents[name]
        if not agent.alive:
            return
        odom = self.world.odometry(name)
        agent.knowledge.track(odom.pose)
        pose = agent.knowledge.fleet_pose(odom.pose)
        inputs = FleetInputs(name, t, pose, agent.knowledge.peer_views(t), agent.knowledge.estimate_view(t))
        out = agent.controller.step(inputs)
        self._control_steps += 1
        self._barrier_steps += int(out.barrier_active)
        self.result.infeasible_steps += int(not out.feasible)
        if out.fallback is not None:
            # The daemon would switch to detection: turn in place until someone sees the target.
            self.world.command_velocity(name, 0.0, self.settings.search_rate_radps)
        else:
            self.world.command_velocity(name, out.command.linear_mps, out.command.angular_radps)

    def _on_publish(self, t: float, name: str, _: bytes) -> None:
        self._push(t + 1.0 / self.opts.mesh_hz, "publish", name)
        agent = self.agents[name]
        if not agent.alive:
            return
        odom = self.world.odometry(name)
        report = agent.knowledge.publish_report()
        est = agent.knowledge.estimate(t)
        local = LocalState(
            t, odom.pose.x_m, odom.pose.y_m, wrap_angle(odom.pose.theta_rad), odom.linear_mps,
            odom.angular_radps, mode=self.opts.behavior, point_ahead_m=agent.controller.point_ahead_m,
            target=report, estimate=None if est is None else report_of_estimate(est),
        )
        agent.seq += 1
        state = make_state(local, name, agent.boot, agent.seq)
        self.result.messages += 1
        self._push(t + self.opts.mesh_latency_s, "deliver", name, encode(state))

    def _on_deliver(self, t: float, sender: str, payload: bytes) -> None:
        """One publication reaches every other robot: decoded and validated once (the bytes are
        the same for all), then each receiver's inbox applies its own ordering rules."""
        message = self._wire.decode(payload)
        for name, agent in self.agents.items():
            if name == sender or not agent.alive:
                continue
            accepted = agent.inbox.accept_decoded(message, expect=State) if message is not None else None
            if isinstance(accepted, State):
                agent.knowledge.on_state(accepted, t)

    def _on_kill(self, t: float, name: str, _: bytes) -> None:
        self.agents[name].alive = False
        self.world.park(name)

    def _on_revive(self, t: float, name: str, _: bytes) -> None:
        agent = self.agents[name]
        if not self.world.present(name):
            self.world.unpark(name, self.world.pose(name))  # where it was taken off; odometry restarts there
        agent.alive = True
        agent.boot += 1
        agent.seq = 0
        agent.knowledge = FleetKnowledge(
            name, self.opts.peer_timeout_s, joint=self.opts.joint, fleet_size=len(self.scenario.robots)
        )
        agent.controller = FleetController(agent.controller.kind, self.settings)

    def _on_sample(self, t: float, _: str, __: bytes) -> None:
        self._push(t + 1.0 / self.opts.sample_hz, "sample", "")
        alive = [n for n, a in self.agents.items() if a.alive]
        poses = {n: self.world.pose(n) for n in alive}
        tgt = self.world.target()
        r = self.result
        pts = [(p.x_m, p.y_m) for p in poses.values()]
        for i, a in enumerate(pts):
            r.min_target_distance_m = min(r.min_target_distance_m, math.hypot(a[0] - tgt.x_m, a[1] - tgt.y_m))
            for b in pts[:i]:
                r.min_separation_m = min(r.min_separation_m, math.dist(a, b))
        spacing = spacing_errors_rad((tgt.x_m, tgt.y_m), pts)
        r.spacing_trace.append((t, len(alive), math.degrees(max(spacing, default=0.0))))
        if t < self.opts.settle_s:
            return
        if self.opts.behavior == "encircle":
            rd = self.settings.encircle.radius_m
            self._radius_sq += [(math.hypot(x - tgt.x_m, y - tgt.y_m) - rd) ** 2 for x, y in pts]
            r.spacing_error_max_deg = max(
                0.0 if math.isnan(r.spacing_error_max_deg) else r.spacing_error_max_deg,
                math.degrees(max(spacing, default=0.0)),
            )
        if self.opts.behavior == "formation" and alive:
            fp = self.settings.formation
            slots = offsets(fp.shape, len(alive), fp.spacing_m)
            ids = sorted(alive)
            self._formation_sq += [
                (poses[rid].x_m - tgt.x_m - slots[k][0]) ** 2 + (poses[rid].y_m - tgt.y_m - slots[k][1]) ** 2
                for k, rid in enumerate(ids)
            ]
        for n in alive:
            est = self.agents[n].knowledge.estimate(t)
            if est is not None:
                self._est_sq.append((est.x_m - tgt.x_m) ** 2 + (est.y_m - tgt.y_m) ** 2)

    def _finish(self, wall: float) -> SimResult:
        r = self.result
        r.wall_s = wall
        r.realtime_factor = self.opts.duration_s / wall if wall > 0 else math.inf
        if self._radius_sq:
            r.radius_error_rms_m = math.sqrt(sum(self._radius_sq) / len(self._radius_sq))
        if self._formation_sq:
            r.formation_error_rms_m = math.sqrt(sum(self._formation_sq) / len(self._formation_sq))
        if self._est_sq:
            r.target_estimate_error_rms_m = math.sqrt(sum(self._est_sq) / len(self._est_sq))
        kinds = dict(self.world.counters)
        r.collision_kinds = {k: v for k, v in kinds.items() if k.startswith("robot_")}
        r.collisions = sum(v for k, v in r.collision_kinds.items() if k in ("robot_robot", "robot_target"))
        r.mesh_dropped = self._wire.dropped_total + sum(a.inbox.dropped_total for a in self.agents.values())
        r.barrier_active_fraction = self._barrier_steps / max(1, self._control_steps)
        return r

