"""``qbotd replay FILE.mcap [--calibration FILE]``: re-detect on recorded frames, report differences."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from qbotd.cli.common import (
    CliError,
    add_config_options,
    existing_file,
    positive_float,
    print_json,
    robot_config_from_args,
)

SHOWN_DIFFS = 15


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser("replay", help="re-run vision on a recording's frames and compare with what was recorded")
    p.add_argument("file", type=Path, metavar="FILE.mcap", help="a recording with camera frames (--record-image-hz > 0)")
    p.add_argument("--calibration", type=existing_file, default=None, metavar="FILE", help="colour calibration TOML to try instead of the config's")
    p.add_argument("--robot", action="append", default=None, metavar="ID", help="only this robot's frames (repeatable)")
    p.add_argument("--shift-px", type=positive_float, default=1.0, help="centroid moves above this count as shifted (default 1 px)")
    add_config_options(p)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from qbotd.perception.calibration import load_calibration
    from qbotd.perception.pipeline import VisionPipeline
    from qbotd.telemetry.reading import open_recording
    from qbotd.telemetry.replay import replay

    config = robot_config_from_args(args)
    recording = open_recording(args.file)
    robots = args.robot or recording.robots()
    if not any(recording.on(f"/{r}/image") for r in robots):
        raise CliError(f"{args.file}: no camera frames recorded for {', '.join(robots) or 'any robot'} (record with --record-image-hz > 0)")
    intrinsics = config.camera.intrinsics()
    pipeline = VisionPipeline(config.vision, intrinsics, config.camera.mount(), robot_radius_m=config.limits.robot_radius_m)
    if args.calibration is not None:
        pipeline.apply_calibration(load_calibration(args.calibration))
    report = replay(recording, pipeline, intrinsics, robots=robots, shift_px=args.shift_px)
    if args.json:
        print_json({"file": str(args.file), "calibration": str(args.calibration) if args.calibration else None, **report.as_dict()})
        return 0
    print(
        f"{args.file}: {report.frames} frames, {report.compared} compared: {report.same} same, "
        f"{report.shifted} shifted (> {args.shift_px:g} px), {report.added} added, {report.lost} lost"
        + (f", {report.errors} errors" if report.errors else "")
        + (f", {report.unmatched} without a recorded observation" if report.unmatched else "")
    )
    if report.same + report.shifted:
        print(f"  centroid shift: mean {report.mean_shift_px:.2f} px, max {report.max_shift_px:.2f} px")
    if "jpeg" in report.image_formats:
        print("  note: frames were recorded as JPEG; record with --record-image-format png for an exact replay")
    if report.missing_depth:
        print(f"  note: {report.missing_depth} frames had no depth image (replayed without depth)")
    for d in report.diffs[:SHOWN_DIFFS]:
        where = f"{d.robot} t={d.stamp_s:.3f}s"
        if d.kind == "shifted":
            print(f"  {where} shifted {d.shift_px:.1f} px {d.recorded_uv} -> {d.replayed_uv}")
        else:
            print(f"  {where} {d.kind} {d.detail}".rstrip())
    if len(report.diffs) > SHOWN_DIFFS:
        print(f"  … {len(report.diffs) - SHOWN_DIFFS} more (see --json)")
    return 0
