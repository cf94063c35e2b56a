"""N real :class:`~qbotd.daemon.app.Daemon` instances in one process, on simulated time.

Each robot is the production stack: ``FakeDriver.in_world`` on ONE shared
:class:`~qbotd.world.world.World`, the daemon's mode machine, control loop and vision task, and
the fleet component (mesh node + shared estimate + ``encircle``/``formation`` modes) talking over
real ZeroMQ sockets (``inproc://``, one shared context, plain mode: nothing leaves the process).
The event loop is looptime's: its clock jumps forward whenever every task is waiting, so the
daemons run as fast as the CPU allows while every timer, timeout and rate in them stays exact.

Vision: with ``render`` the fake camera renders every frame and the daemon runs the real
:class:`~qbotd.perception.pipeline.VisionPipeline` on it; without, the camera delivers a 1×1
frame and the pipeline is :class:`GeometricPipeline` — the renderer's
:class:`~qbotd.world.sensor.GeometricSensor` on the world's scene at the frame's time, i.e. the
same observations with the same noise model, no pixels.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from qbotd.behaviors.encircle import spacing_errors_rad
from qbotd.config.fleet import FleetConfig, Member, MeshSection
from qbotd.config.robot import RobotConfig, load_robot_config
from qbotd.core.observation import Perception
from qbotd.core.robot import RgbdFrame
from qbotd.sim.fleet import SimOptions, SimResult, build_scenario
from qbotd.telemetry import sink as tm
from qbotd.telemetry.scene3d import scene_payload
from qbotd.telemetry.sink import TelemetrySink
from qbotd.world.scene import CameraPose, Scene
from qbotd.world.sensor import GeometricSensor, SensorNoise
from qbotd.world.world import World


class BlankRenderer:
    """The fake camera's renderer when nothing looks at pixels: a 1×1 frame, no depth."""

    def render(self, scene: Scene, camera: CameraPose) -> tuple[Any, Any]:
        return np.zeros((1, 1, 3), np.uint8), np.zeros((1, 1), np.uint16)


class GeometricPipeline:
    """``process(frame) -> Perception`` from the scene geometry at the frame's time."""

    def __init__(self, world: World, robot: str, sensor: GeometricSensor) -> None:
        self.world = world
        self.robot = robot
        self.sensor = sensor

    def process(self, frame: RgbdFrame) -> Perception:
        scene = self.world.scene(for_robot=self.robot)
        camera = self.world.camera_pose(self.robot, self.sensor.mount)
        perception = self.sensor.perceive(scene, camera, frame.stamp_s)
        return Perception(perception.target, perception.obstacles, frame.seq, perception.extras)

    def apply_calibration(self, cal: Any) -> None:
        return None

    def maintain(self) -> bool:
        return False


def inproc_fleet(names: list[str], base: FleetConfig) -> FleetConfig:
    """``base``'s laws with one inproc endpoint pair per robot, plain mode (in-process only)."""
    robots = [Member(id=n, pub=f"inproc://sim-{n}-pub", router=f"inproc://sim-{n}-router") for n in names]
    mesh = msgspec.structs.replace(base.mesh, security="plain") if base.mesh else MeshSection(security="plain")
    return msgspec.structs.replace(base, robots=robots, mesh=mesh)


def robot_config(name: str, opts: SimOptions) -> RobotConfig:
    return load_robot_config(
        None,
        [("robot.id", name), ("fake.name", name), ("fake.seed", opts.seed), ("camera.rate_hz", 30.0),
         ("modes.startup_frame_timeout_s", 5.0)],
    )


async def _run(
    opts: SimOptions,
    base_fleet: FleetConfig,
    sink: TelemetrySink | None = None,
    on_sample: Callable[[float], None] | None = None,
) -> SimResult:
    import zmq.asyncio

    from qbotd.daemon.app import Daemon, DaemonOptions
    from qbotd.drivers.fake.driver import FakeDriver
    from qbotd.drivers.fake.link import LoopClock
    from qbotd.fleet.component import FleetComponent, fleet_extension

    first = robot_config("qbot1", opts)
    limits = first.limits
    scenario = build_scenario(opts, limits)
    world = World(scenario, limits, seed=opts.seed, substep_s=opts.world_substep_s)
    names = [r.name for r in scenario.robots]
    fleet = inproc_fleet(names, base_fleet)
    ctx = zmq.asyncio.Context()
    clock = LoopClock(0.0)
    daemons: list[Daemon] = []
    components: list[FleetComponent] = []
    for i, name in enumerate(names):
        config = robot_config(name, opts)
        if opts.render:
            from qbotd.world.kinect_sensor import KinectNoise
            from qbotd.world.render import Renderer

            renderer: Any = Renderer(config.camera.intrinsics(), None if opts.vision_noise else KinectNoise.ideal(), opts.seed * 1000 + i)
            pipeline = None
        else:
            renderer = BlankRenderer()
            noise = SensorNoise() if opts.vision_noise else SensorNoise.ideal()
            pipeline = GeometricPipeline(
                world, name, GeometricSensor(config.camera.intrinsics(), config.camera.mount(), noise, opts.seed * 1000 + i)
            )
        driver = FakeDriver.in_world(config, world, clock, renderer)
        auto = "" if opts.behavior == "follow" else opts.behavior  # follow: the daemon's own modes
        component, specs = fleet_extension(fleet, Path("."), auto_mode=auto, context=ctx)
        components.append(component)
        daemons.append(
            Daemon(config, driver, sink=sink, components=[component], modes=specs, pipeline=pipeline,
                   options=DaemonOptions(vision_inline=True, serve_socket=False))
        )
    result = SimResult(opts.behavior, len(names), opts.duration_s, opts.settle_s, opts.seed)
    # follow is scored against the pursuit's stand-off distance, encircle against r_d.
    radius = first.control.standoff_m if opts.behavior == "follow" else base_fleet.encircle.radius_m
    radius_sq: list[float] = []
    est_sq: list[float] = []
    loop = asyncio.get_running_loop()
    tasks = [asyncio.create_task(d.run()) for d in daemons]
    start_wall = time.perf_counter()
    t0 = loop.time()
    if sink is not None:
        sink.record(tm.topic("world", "scene"), t0, scene_payload(world.scene()))
    try:
        while (t := loop.time() - t0) < opts.duration_s:
            await asyncio.sleep(1.0 / opts.sample_hz)
            for task in tasks:
                if task.done():
                    task.result()
            world.advance_to(clock())
            tgt = world.target()
            if sink is not None:
                _record_truth(sink, loop.time(), world, names)
            if on_sample is not None:
                on_sample(t)
            pts = [(world.pose(n).x_m, world.pose(n).y_m) for n in names]
            for k, a in enumerate(pts):
                result.min_target_distance_m = min(result.min_target_distance_m, math.hypot(a[0] - tgt.x_m, a[1] - tgt.y_m))
                for b in pts[:k]:
                    result.min_separation_m = min(result.min_separation_m, math.dist(a, b))
            spacing = math.degrees(max(spacing_errors_rad((tgt.x_m, tgt.y_m), pts), default=0.0))
            result.spacing_trace.append((t, len(pts), spacing))
            if t >= opts.settle_s:
                radius_sq += [(math.hypot(x - tgt.x_m, y - tgt.y_m) - radius) ** 2 for x, y in pts]
                result.spacing_error_max_deg = spacing if math.isnan(result.spacing_error_max_deg) else max(result.spacing_error_max_deg, spacing)
                for comp in components:
                    est = comp.knowledge.estimate(comp.now()) if comp.knowledge is not None else None
                    if est is not None:
                        est_sq.append((est.x_m - tgt.x_m) ** 2 + (est.y_m - tgt.y_m) ** 2)
    finally:
        for d in daemons:
            await d.stop()
        await asyncio.gather(*tasks, return_exceptions=True)
        ctx.term()
    wall = time.perf_counter() - start_wall
    result.wall_s = wall
    result.realtime_factor = opts.duration_s / wall if wall > 0 else math.inf
    if radius_sq:
        result.radius_error_rms_m = math.sqrt(sum(radius_sq) / len(radius_sq))
    if est_sq:
        result.target_estimate_error_rms_m = math.sqrt(sum(est_sq) / len(est_sq))
    kinds = {k: v for k, v in world.counters.items() if k.startswith("robot_")}
    result.collision_kinds = kinds
    result.collisions = kinds.get("robot_robot", 0) + kinds.get("robot_target", 0)
    result.modes = {d.robot_id: d.mode for d in daemons}
    return result


def _record_truth(sink: TelemetrySink, stamp_s: float, world: World, names: list[str]) -> None:
    """The world's ground truth next to what the daemons record: the ball and every true pose."""
    tgt = world.target()
    sink.record(tm.topic("world", "target"), stamp_s, {"x_m": tgt.x_m, "y_m": tgt.y_m, "vx_mps": tgt.vx_mps, "vy_mps": tgt.vy_mps})
    for name in names:
        pose = world.pose(name)
        sink.record(tm.topic("world", f"{name}_pose"), stamp_s, {**pose.as_dict(), "frame_id": "world"})


def run_daemons(
    opts: SimOptions,
    fleet: FleetConfig,
    sink: TelemetrySink | None = None,
    on_sample: Callable[[float], None] | None = None,
) -> SimResult:
    """Run the simulation on a fresh fast-forwarding (looptime) event loop.

    Every daemon publishes to ``sink`` (stamped in simulated seconds, as the loop's clock is), and
    the world's ground truth is recorded under ``/world/…``; ``on_sample(t_s)`` is called at each
    metrics sample (progress display).
    """
    import looptime

    loop = looptime.new_event_loop(start=0.0, noop_cycles=5)
    try:
        return loop.run_until_complete(_run(opts, fleet, sink, on_sample))
    finally:
        loop.close()
