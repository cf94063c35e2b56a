"""``qbotd bench record``: what recording costs the control loop, and how fast the writer is.

paced: the fleet workload (``qbotd.telemetry.workload``: per robot pose + wheel command at
``--rate`` Hz, 30 Hz camera frames with target/obstacle reports, estimate 10 Hz, mesh/log 1 Hz)
in real time into an MCAP recorder (JPEG frames at 2 Hz + 16-bit PNG depth, the ``--record``
defaults).  Every ``record``/``record_image`` call is timed on the producer thread: that time is
what the control loop pays.  Reports p50/p99/max per call kind and what was dropped.

burst: ``--burst`` JSON records, then ``--burst-frames`` 640×480 frames, as fast as possible: the
writer thread's throughput (messages/s, frames/s) until everything is on disk.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from qbotd.cli.common import positive_float, print_json


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser("record", help="per-call cost of telemetry recording and writer throughput")
    p.add_argument("--duration", type=positive_float, default=10.0, metavar="S", help="paced run length, wall seconds (default 10)")
    p.add_argument("--robots", type=int, default=3, help="robots in the workload (default 3)")
    p.add_argument("--rate", type=positive_float, default=50.0, metavar="HZ", help="control rate per robot (default 50)")
    p.add_argument("--image-format", choices=("jpeg", "png"), default="jpeg")
    p.add_argument("--burst", type=int, default=200_000, metavar="N", help="records in the throughput burst")
    p.add_argument("--burst-frames", type=int, default=100, metavar="N", help="frames in the image burst")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=run)


class _Timed:
    """Wraps a sink and times each call on the caller's thread (ns)."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.record_ns: list[int] = []
        self.image_ns: list[int] = []

    def record(self, topic: str, stamp_s: float, payload: Mapping[str, Any]) -> None:
        t0 = time.perf_counter_ns()
        self.inner.record(topic, stamp_s, payload)
        self.record_ns.append(time.perf_counter_ns() - t0)

    def record_image(self, topic: str, stamp_s: float, rgb: npt.NDArray[np.uint8], annotations: Sequence[Mapping[str, Any]] = (), depth_mm: Any = None) -> None:
        t0 = time.perf_counter_ns()
        self.inner.record_image(topic, stamp_s, rgb, annotations, depth_mm=depth_mm)
        self.image_ns.append(time.perf_counter_ns() - t0)

    def close(self) -> None:
        self.inner.close()


def _pcts(ns: list[int]) -> dict[str, float]:
    if not ns:
        return {"calls": 0}
    a = np.asarray(ns, dtype=np.float64) / 1000.0
    return {"calls": len(ns), "p50_us": round(float(np.percentile(a, 50)), 2), "p99_us": round(float(np.percentile(a, 99)), 2), "max_us": round(float(a.max()), 1)}


def _machine() -> dict[str, Any]:
    from qbotd.cli.bench.render import machine

    return {**machine(), "load_1min": round(os.getloadavg()[0], 2)}


def _paced(args: argparse.Namespace, out_dir: Path) -> dict[str, Any]:
    from qbotd.telemetry.bridge import ImageSettings
    from qbotd.telemetry.mcap_recorder import McapRecorder
    from qbotd.telemetry.workload import FleetWorkload

    rec = McapRecorder(out_dir / "paced.mcap", images=ImageSettings(rate_hz=2.0, format=args.image_format), encircle_radius_m=0.8)
    timed = _Timed(rec)
    workload = FleetWorkload(args.robots, seed=0, frame_pool=8)
    start = time.perf_counter()

    def pace(t_s: float) -> None:
        delay = start + t_s - time.perf_counter()
        if delay > 0:
            time.sleep(delay)

    load = workload.run(timed, args.duration, rate_hz=args.rate, frame_hz=30.0, images=True, on_step=pace)
    close_t0 = time.perf_counter()
    rec.close()
    stats = rec.stats()
    return {
        "robots": args.robots, "rate_hz": args.rate, "duration_s": args.duration, "image_format": args.image_format,
        "records": load.records, "frames_offered": load.frames,
        "record": _pcts(timed.record_ns), "record_image": _pcts(timed.image_ns),
        "dropped_queue": stats.dropped_queue, "dropped_images": stats.dropped_images, "errors": stats.errors,
        "written": stats.written, "file_mb": round((out_dir / "paced.mcap").stat().st_size / 1e6, 2),
        "close_s": round(time.perf_counter() - close_t0, 3),
    }


def _burst(args: argparse.Namespace, out_dir: Path) -> dict[str, Any]:
    from qbotd.telemetry.bridge import ImageSettings, wait_idle
    from qbotd.telemetry.mcap_recorder import McapRecorder
    from qbotd.telemetry.workload import render_ball_frame

    rec = McapRecorder(out_dir / "burst.mcap", queue_size=max(args.burst, 1), images=ImageSettings(rate_hz=1e6, format=args.image_format))
    t0 = time.perf_counter()
    for i in range(args.burst):
        rec.record("/qbot1/wheel_cmd", i * 0.001, {"linear_mps": 0.3, "angular_radps": 0.1, "left_mps": 0.29, "right_mps": 0.31, "saturated": False})
    produced = time.perf_counter() - t0
    wait_idle(rec, 600.0)
    drained = time.perf_counter() - t0
    rgb, depth = render_ball_frame(320.0, 280.0, 0.8)
    t1 = time.perf_counter()
    for k in range(args.burst_frames):
        rec.record_image("/qbot1/image", 1000.0 + k, rgb, [{"kind": "circle", "u_px": 320, "v_px": 280, "radius_px": 80}], depth_mm=depth)
        wait_idle(rec, 60.0)  # one frame in flight: the writer's encode rate, nothing replaced
    frames_s = time.perf_counter() - t1
    rec.close()
    stats = rec.stats()
    return {
        "records": args.burst, "producer_records_per_s": round(args.burst / produced), "writer_records_per_s": round(args.burst / drained),
        "frames": args.burst_frames, "writer_frames_per_s": round(args.burst_frames / frames_s, 1), "image_format": args.image_format,
        "dropped_queue": stats.dropped_queue, "errors": stats.errors,
    }


def run(args: argparse.Namespace) -> int:
    with tempfile.TemporaryDirectory(prefix="qbotd-bench-record-") as tmp:
        paced = _paced(args, Path(tmp))
        burst = _burst(args, Path(tmp))
    result = {"machine": _machine(), "paced": paced, "burst": burst}
    if args.json:
        print_json(result)
        return 0
    m = result["machine"]
    print(f"machine: {m['nproc']} cpus, {m['cpu']}, python {m['python']}, load {m['load_1min']}")
    r, i = paced["record"], paced["record_image"]
    print(f"paced  {paced['robots']} robots x {paced['rate_hz']:g} Hz for {paced['duration_s']:g} s ({paced['records']} records, {paced['frames_offered']} frames, {paced['image_format']} at 2 Hz):")
    print(f"  record()       p50 {r['p50_us']} us  p99 {r['p99_us']} us  max {r['max_us']} us  ({r['calls']} calls)")
    print(f"  record_image() p50 {i['p50_us']} us  p99 {i['p99_us']} us  max {i['max_us']} us  ({i['calls']} calls)")
    print(f"  dropped: queue {paced['dropped_queue']}, images {paced['dropped_images']}; errors {paced['errors']}; file {paced['file_mb']} MB; close {paced['close_s']} s")
    print(f"burst  {burst['records']} records: producer {burst['producer_records_per_s']}/s, writer {burst['writer_records_per_s']}/s; "
          f"{burst['frames']} frames: writer {burst['writer_frames_per_s']} frames/s ({burst['image_format']} + depth PNG)")
    return 0
