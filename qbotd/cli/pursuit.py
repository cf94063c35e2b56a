"""``qbotd pursuit``: evaluate the vision-based follow law against a moving ball (noisy camera)."""

from __future__ import annotations

import argparse
from typing import Any

from qbotd.cli.common import (
    CliError,
    add_config_options,
    non_negative_int,
    positive_float,
    positive_int,
    print_json,
    robot_config_from_args,
)


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "pursuit",
        help="evaluate the follow law on seeded random chases (success rate, time to reach)",
        description="Seeded random starts; the ball moves straight, on a circle or as a random walk; "
        "the robot sees it only through a noisy 30 Hz camera model.",
    )
    p.add_argument("--runs", type=positive_int, default=100, help="number of seeded runs (default 100)")
    p.add_argument("--seed", type=non_negative_int, default=0, help="first seed (default 0)")
    p.add_argument("--motion", choices=("straight", "circle", "random"), default=None, help="only this motion (default: cycle all three)")
    p.add_argument("--target-speed", type=positive_float, default=0.5, metavar="MPS", help="top ball speed; each run draws 20–100 %% of it (default 0.5)")
    p.add_argument("--duration", type=positive_float, default=30.0, metavar="S", help="seconds per run (default 30)")
    p.add_argument("--rate", type=positive_float, default=None, metavar="HZ", help="control rate (default control.rate_hz)")
    p.add_argument("--max-linear", type=positive_float, default=None, metavar="MPS", help="robot top speed (default control.max_linear_mps)")
    p.add_argument("--reverse", type=float, default=None, metavar="MPS", help="allowed backing-away speed (default control.pursuit_max_reverse_mps)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    add_config_options(p)
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from qbotd.behaviors.pursuit import PursuitGains
    from qbotd.sim.pursuit import PursuitSetup, SensorModel, evaluate

    extra: list[tuple[str, Any]] = []
    if args.max_linear is not None:
        extra.append(("control.max_linear_mps", args.max_linear))
    if args.reverse is not None:
        extra.append(("control.pursuit_max_reverse_mps", args.reverse))
    config = robot_config_from_args(args, extra)
    cam = config.camera
    try:
        setup = PursuitSetup(
            gains=PursuitGains.from_settings(config.control),
            limits=config.limits,
            intrinsics=cam.intrinsics(),
            mount=cam.mount(),
            sensor=replace(SensorModel(), rate_hz=cam.rate_hz),
            control_rate_hz=config.control.rate_hz if args.rate is None else args.rate,
            duration_s=args.duration,
        )
        summary = evaluate(args.runs, setup, args.seed, args.motion, args.target_speed)
    except ValueError as exc:
        raise CliError(str(exc), exit_code=2) from None
    if args.json:
        print_json(summary)
        return 0
    ttr = summary["time_to_reach_s"]
    print(f"{summary['runs']} runs, ball ≤ {summary['max_target_speed_mps']:g} m/s, robot ≤ {summary['robot_max_linear_mps']:g} m/s, reverse ≤ {summary['max_reverse_mps']:g} m/s")
    print(f"  success {100 * summary['success_rate']:.1f} % (reached {summary['standoff_m']:g} ± {summary['tolerance_m']:g} m and held it after {summary['settle_s']:g} s)")
    if ttr["median"] is not None:
        print(f"  time to reach: median {ttr['median']:.2f} s, p95 {ttr['p95']:.2f} s, max {ttr['max']:.2f} s")
    for name, group in summary["by_motion"].items():
        print(f"  {name:8s} {100 * group['success_rate']:.1f} % of {group['runs']}")
    if summary["failed_seeds"]:
        print(f"  failed seeds: {summary['failed_seeds']}")
    return 0
