"""``qbotd bench render``: time one 640×480 RGB-D frame of the synthetic Kinect (target ≤ 5 ms
median on one core), and the rendering-free geometric sensor that replaces it in large sims."""

from __future__ import annotations

import argparse
import math
import os
import platform
import time
from typing import Any


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "render", help="time the synthetic Kinect renderer and the geometric sensor (one core)"
    )
    p.add_argument("--frames", type=int, default=300, help="frames to render (default 300)")
    p.add_argument("--tilt-deg", type=float, default=0.0, help="camera tilt, degrees down (default 0, the config default)")
    p.add_argument("--noise", choices=("realistic", "ideal"), default="realistic", help="Kinect noise model (default realistic)")
    p.add_argument("--floor-tile-m", type=float, default=0.0, help="floor checkerboard tile size, m (default 0: plain floor)")
    p.add_argument(
        "--vision-errors", action="store_true",
        help="also run the vision pipeline on rendered frames at 0.8-3.5 m and report its errors next to the geometric sensor's noise",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run)


def machine() -> dict[str, Any]:
    """What the numbers were measured on (``wall`` times suffer when other processes share the
    cores: compare ``load_average`` with ``nproc``)."""
    model = platform.processor() or ""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"cpu": model, "nproc": os.cpu_count(), "python": platform.python_version(), "threads": 1}


def bench_scene() -> Any:
    """A representative lab scene: room, target, a distractor, two other robots, two boxes."""
    from qbotd.world.scene import Box, Cylinder, RectRoom, Scene, Sphere

    return Scene(
        spheres=(Sphere(1.8, 0.3, 0.12, 0.12, (235, 205, 30), True), Sphere(2.6, -0.9, 0.12, 0.12, (200, 40, 40))),
        cylinders=(Cylinder(1.2, -0.6, 0.175, 0.45, (40, 40, 48), "qbot2"), Cylinder(3.0, 0.8, 0.175, 0.45, (40, 40, 48), "qbot3")),
        boxes=(Box(2.2, 1.4, 0.5, 0.5, 0.4, (150, 90, 40), 0.3), Box(-1.5, -1.0, 0.6, 0.4, 0.5, (90, 110, 150))),
        room=RectRoom(-3.0, -3.0, 4.0, 3.0),
    )


def vision_errors(frames_per_distance: int = 12) -> list[dict[str, Any]]:
    """RMS errors of the vision pipeline on rendered frames (realistic Kinect noise) and of the
    geometric sensor's default noise, against exact geometry, at several distances."""
    import numpy as np

    from qbotd.core.camera import CameraIntrinsics, CameraMount
    from qbotd.core.geometry import Pose2D
    from qbotd.core.robot import RgbdFrame
    from qbotd.perception.pipeline import VisionPipeline
    from qbotd.perception.settings import VisionSettings
    from qbotd.world.kinect_sensor import KinectNoise
    from qbotd.world.render import Renderer
    from qbotd.world.scene import CameraPose, RectRoom, Scene, Sphere
    from qbotd.world.sensor import GeometricSensor, SensorNoise

    intr, mount = CameraIntrinsics(), CameraMount()
    vision = VisionPipeline(VisionSettings(), intr, mount)
    renderer = Renderer(intr, KinectNoise.realistic(), seed=1)
    exact = GeometricSensor(intr, mount, SensorNoise.ideal())
    model = GeometricSensor(intr, mount, seed=1)
    camera = CameraPose(Pose2D())
    rng = np.random.default_rng(0)
    rows: list[dict[str, Any]] = []
    for dist in (0.8, 1.5, 2.5, 3.5):
        vis: list[tuple[float, float, float]] = []
        mod: list[tuple[float, float, float]] = []
        for i in range(frames_per_distance):
            b = rng.uniform(-0.35, 0.35)
            ball = Sphere(0.1 + dist * math.cos(b), dist * math.sin(b), 0.12, 0.12, (235, 205, 30), True)
            scene = Scene(spheres=(ball,), room=RectRoom(-2.0, -4.0, 6.0, 4.0))
            truth = exact.observe(scene, camera, 0.0)
            rgb, depth = renderer.render(scene, camera)
            seen = vision.process(RgbdFrame(rgb, depth, 0.0, i, intr)).target
            if truth.detected and seen.detected:
                vis.append((seen.u_px - truth.u_px, seen.radius_px - truth.radius_px, seen.range_m - truth.range_m))
            o = model.observe(scene, camera, 0.0)
            mod.append((o.u_px - truth.u_px, o.radius_px - truth.radius_px, o.range_m - truth.range_m))
        rv = np.sqrt(np.nanmean(np.square(vis), axis=0)) if vis else np.full(3, math.nan)
        rm = np.sqrt(np.nanmean(np.square(mod), axis=0))
        rows.append({
            "distance_m": dist, "frames": len(vis),
            "vision_u_px": float(rv[0]), "model_u_px": float(rm[0]),
            "vision_radius_px": float(rv[1]), "model_radius_px": float(rm[1]),
            "vision_range_mm": 1e3 * float(rv[2]), "model_range_mm": 1e3 * float(rm[2]),
        })
    return rows


def _percentile(sorted_ms: list[float], q: float) -> float:
    k = min(len(sorted_ms) - 1, max(0, math.ceil(q * len(sorted_ms)) - 1))
    return sorted_ms[k]


def run(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from qbotd.cli.common import CliError, print_json
    from qbotd.core.camera import CameraIntrinsics, CameraMount
    from qbotd.core.geometry import Pose2D
    from qbotd.world.kinect_sensor import KinectNoise
    from qbotd.world.render import Renderer
    from qbotd.world.scene import CameraPose
    from qbotd.world.sensor import GeometricSensor

    if args.frames < 1:
        raise CliError(f"--frames must be >= 1, got {args.frames}", exit_code=2)
    cv2.setNumThreads(1)
    intr = CameraIntrinsics()
    noise = KinectNoise.realistic() if args.noise == "realistic" else KinectNoise.ideal()
    if not (args.floor_tile_m >= 0 and math.isfinite(args.floor_tile_m)):
        raise CliError(f"--floor-tile-m must be a finite number >= 0, got {args.floor_tile_m}", exit_code=2)
    renderer = Renderer(intr, noise, seed=0, floor_tile_m=args.floor_tile_m)
    scene = bench_scene()
    tilt = math.radians(args.tilt_deg)
    # The robot turns on the spot and creeps forward: every frame is a new pose (no pose cache).
    poses = [CameraPose(Pose2D(0.002 * i % 0.5, 0.0, 0.35 * math.sin(0.05 * i)), tilt_rad=tilt) for i in range(args.frames)]
    for pose in poses[:5]:
        renderer.render(scene, pose)
    times: list[float] = []
    cpu: list[float] = []
    for pose in poses:
        t0, c0 = time.perf_counter(), time.thread_time()
        renderer.render(scene, pose)
        times.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.thread_time() - c0) * 1e3)
    sensor = GeometricSensor(intr, CameraMount(tilt_rad=tilt), seed=0)
    obs_us: list[float] = []
    obst_us: list[float] = []
    for pose in poses:
        t0 = time.perf_counter()
        sensor.observe(scene, pose, 0.0)
        t1 = time.perf_counter()
        sensor.obstacles(scene, pose, 0.0)
        t2 = time.perf_counter()
        obs_us.append((t1 - t0) * 1e6)
        obst_us.append((t2 - t1) * 1e6)
    times.sort()
    errors = vision_errors() if args.vision_errors else None
    result = {
        "frames": len(times),
        "width_px": intr.width_px,
        "height_px": intr.height_px,
        "noise": args.noise,
        "tilt_deg": args.tilt_deg,
        "floor_tile_m": args.floor_tile_m,
        "median_ms": round(float(np.median(times)), 3),
        "p99_ms": round(_percentile(times, 0.99), 3),
        "mean_ms": round(float(np.mean(times)), 3),
        "cpu_median_ms": round(float(np.median(cpu)), 3),
        "load_average": round(os.getloadavg()[0], 2),
        "sensor_observe_median_us": round(float(np.median(obs_us)), 1),
        "sensor_obstacles_median_us": round(float(np.median(obst_us)), 1),
        "machine": machine(),
    }
    if errors is not None:
        result["vision_errors"] = errors
    if args.json:
        print_json(result)
    else:
        m = result["machine"]
        tiles = f", floor tiles {args.floor_tile_m:g} m" if args.floor_tile_m > 0 else ""
        print(f"render {intr.width_px}x{intr.height_px} RGB-D, {args.noise} noise, tilt {args.tilt_deg:g} deg{tiles}, {len(times)} frames, 1 thread")
        print(f"  median {result['median_ms']:.2f} ms   p99 {result['p99_ms']:.2f} ms   mean {result['mean_ms']:.2f} ms   (CPU time median {result['cpu_median_ms']:.2f} ms)")
        print(f"geometric sensor: observe {result['sensor_observe_median_us']:.0f} us, obstacles {result['sensor_obstacles_median_us']:.0f} us (median)")
        print(f"machine: {m['cpu']} ({m['nproc']} cpus), Python {m['python']}, load average {result['load_average']}")
        if errors is not None:
            print("vision on rendered frames vs the geometric sensor's default noise (RMS error):")
            print("  distance_m  frames  vision_u_px  model_u_px  vision_radius_px  model_radius_px  vision_range_mm  model_range_mm")
            for row in errors:
                print(
                    f"  {row['distance_m']:10.1f}  {row['frames']:6d}  {row['vision_u_px']:11.3f}  {row['model_u_px']:10.3f}"
                    f"  {row['vision_radius_px']:16.3f}  {row['model_radius_px']:15.3f}  {row['vision_range_mm']:15.2f}  {row['model_range_mm']:14.2f}"
                )
    return 0
