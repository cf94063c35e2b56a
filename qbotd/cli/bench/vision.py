"""``qbotd bench vision``: time the full pipeline on 640×480 RGB-D frames against the baseline.

Frames: deterministic synthetic Kinect frames from the fake world's renderer
(``qbotd.world.synthetic``, seed 0): target at 0.5–4 m, distractors, three light levels.
The first pass over the frames (also the warm-up) measures accuracy against the exact ground
truth: ``detection_rate`` (centroid within 3 px), ``centroid_error_px_median``,
``range_error_median`` (relative, frames with a depth reading).
The pipeline (colour + blobs + refinement + depth corroboration + obstacles) and the baseline
(``qbotd.perception.baseline``) run in the same process on the same frames, one OpenCV thread
(``cv2.setNumThreads(1)``) so the numbers are single-core.  ``median_ms``/``p99_ms`` are wall
time; ``cpu_median_ms``/``cpu_p99_ms`` the thread's CPU time for the same calls — on a shared
machine the wall-time tail is other processes preempting this one, the CPU time is what the
pipeline itself costs on one core.
"""

from __future__ import annotations

import argparse
import platform
import time
from typing import Any


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser("vision", help="vision pipeline latency vs. the numpy/scipy baseline")
    p.add_argument("--frames", type=int, default=30, help="distinct synthetic frames (default 30)")
    p.add_argument("--iterations", type=int, default=2000, help="timed pipeline calls (default 2000)")
    p.add_argument("--baseline-iterations", type=int, default=150, help="timed baseline calls (default 150)")
    p.add_argument("--method", default="learned", choices=["learned", "scored", "largest", "hough", "mog2"])
    p.add_argument(
        "--scene", default="mixed", choices=["mixed", "still"],
        help="mixed: a new random scene per frame (0.5–4 m, 3 light levels, distractors); still: a camera "
        "that does not move, a resting decoy ball of the target's colour, the target rolling across (docs/vision.md)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from qbotd.cli.common import CliError, print_json
    from qbotd.core.camera import CameraIntrinsics, CameraMount
    from qbotd.core.robot import RgbdFrame
    from qbotd.perception.baseline import baseline_detect
    from qbotd.perception.pipeline import VisionPipeline
    from qbotd.perception.settings import VisionSettings
    from qbotd.world import synthetic

    if args.frames < 1 or args.iterations < 10 or args.baseline_iterations < 5:
        raise CliError("need --frames >= 1, --iterations >= 10, --baseline-iterations >= 5")
    cv2.setNumThreads(1)
    intr = CameraIntrinsics()
    settings = VisionSettings(method=args.method)
    pipe = VisionPipeline(settings, intr, CameraMount())
    if args.scene == "still":
        synth = list(synthetic.still_camera_frames(intr, 60))
    else:
        synth = list(synthetic.frames(intr, args.frames, seed=0))
    frames = [RgbdFrame(f.rgb, f.depth_mm, float(i), i, intr) for i, f in enumerate(synth)]
    targets = [pipe.process(f).target for f in frames]  # in order (mog2 learns the scene); also the warm-up
    in_view = [i for i, f in enumerate(synth) if f.visible_area_px > 0]
    accuracy: dict[str, float] = synthetic.accuracy([synth[i] for i in in_view], [targets[i] for i in in_view])
    out_of_view = len(synth) - len(in_view)
    if out_of_view:
        # A detection while the target is out of view is something else taken for it (the decoy).
        accuracy["detections_without_target"] = sum(t.detected for t, f in zip(targets, synth) if f.visible_area_px == 0)
        accuracy["frames_without_target"] = out_of_view
    for f in frames:
        baseline_detect(f.rgb, f.depth_mm, settings)
    times = []
    cpu = []
    detected = 0
    for i in range(args.iterations):
        f = frames[i % len(frames)]
        c0 = time.thread_time()
        t0 = time.perf_counter()
        out = pipe.process(f)
        times.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
        detected += out.target.detected
    base = []
    for i in range(args.baseline_iterations):
        f = frames[i % len(frames)]
        t0 = time.perf_counter()
        baseline_detect(f.rgb, f.depth_mm, settings)
        base.append(time.perf_counter() - t0)
    ms = np.asarray(times) * 1000.0
    bms = np.asarray(base) * 1000.0
    cms = np.asarray(cpu) * 1000.0
    result = {
        "frames": len(frames),
        "scene": args.scene,
        "iterations": args.iterations,
        "method": args.method,
        "width_px": intr.width_px,
        "height_px": intr.height_px,
        "median_ms": float(np.median(ms)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
        "cpu_median_ms": float(np.median(cms)),
        "cpu_p99_ms": float(np.percentile(cms, 99)),
        "baseline_median_ms": float(np.median(bms)),
        "speedup": float(np.median(bms) / np.median(ms)),
        "detected_fraction": detected / args.iterations,
        **accuracy,
        "opencv_threads": cv2.getNumThreads(),
        "machine": platform.processor() or platform.machine(),
    }
    if args.json:
        print_json(result)
    else:
        print(
            f"vision pipeline ({args.method}) on {intr.width_px}x{intr.height_px} RGB-D: median {result['median_ms']:.3f} ms, "
            f"p99 {result['p99_ms']:.3f} ms (CPU time: median {result['cpu_median_ms']:.3f} ms, p99 {result['cpu_p99_ms']:.3f} ms); "
            f"baseline median {result['baseline_median_ms']:.2f} ms; speedup {result['speedup']:.1f}x"
        )
    return 0
