"""``qbotd sim encircle|formation|follow``: N robots in one simulated world, faster than real time.

Every robot runs the fleet's own code (shared estimate, law, safety QP) on its own sensing and
talks to the others only through encoded mesh messages; the world and time are simulated (see
``qbotd.sim.fleet``).  ``--runs K`` repeats with seeds ``seed … seed+K−1`` and aggregates (the
10-robot zero-collision check).  Metrics are taken on the true poses after ``--settle`` seconds.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from qbotd.cli.common import (
    CliError,
    finite_float,
    non_negative_int,
    positive_float,
    positive_int,
    print_json,
)


def _kill(text: str) -> Any:
    """``ROBOT@T`` or ``ROBOT@T:T2`` (back at T2)."""
    from qbotd.sim.fleet import Kill

    try:
        robot, times = text.split("@", 1)
        at, _, back = times.partition(":")
        return Kill(robot, float(at), float(back) if back else math.inf)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected ROBOT@T or ROBOT@T:T2, got {text!r}") from None


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "sim", help="simulate the fleet (encircle, formation, follow) faster than real time",
        description="Run N robots in one simulated world and report the fleet metrics.",
    )
    p.add_argument("behavior", choices=["encircle", "formation", "follow"])
    p.add_argument("--robots", type=positive_int, default=3)
    p.add_argument("--duration", type=positive_float, default=40.0, metavar="S", help="simulated seconds (default 40)")
    p.add_argument("--settle", type=finite_float, default=20.0, metavar="S", help="metrics after this time (default 20)")
    p.add_argument("--scenario", default="", metavar="FILE", help="scenario TOML (default: the demo world)")
    p.add_argument("--fleet", default=None, metavar="FILE", help="fleet.toml for [encircle]/[formation] (default: $QBOTD_FLEET, /etc/qbotd/fleet.toml, the packaged fleet.toml)")
    p.add_argument("--radius", type=positive_float, default=None, metavar="M",
                   help="override encircle.radius_m (10 robots need about 1.5 m)")
    p.add_argument("--seed", type=non_negative_int, default=0, help="varies start poses and every noise stream")
    p.add_argument("--runs", type=positive_int, default=1, help="repeat with seeds seed..seed+runs-1 and aggregate")
    p.add_argument("--render", action=argparse.BooleanOptionalAction, default=False,
                   help="render every camera frame and run the vision pipeline (default: geometric sensor)")
    p.add_argument("--no-noise", action="store_true", help="ideal sensing (no vision noise)")
    p.add_argument("--kill", type=_kill, action="append", default=[], metavar="ROBOT@T[:T2]",
                   help="take a robot off at T (and back at T2), e.g. qbot3@30:50")
    p.add_argument("--fast", action="store_true",
                   help="the lightweight simulator (same fleet code, no daemon machinery): for many runs or robots")
    p.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    from qbotd.cli.telemetry_args import add_telemetry_arguments

    add_telemetry_arguments(p)
    p.set_defaults(handler=sim_command)


def _fleet(args: argparse.Namespace) -> Any:
    from qbotd.config.fleet import default_fleet_config_path, load_fleet_config

    # --radius is an override like --set: the schema's range and the ring-spacing check apply,
    # the latter also to the --robots simulated (not only to the robots the fleet file lists).
    overrides = [("encircle.radius_m", args.radius)] if args.radius is not None else []
    fleet = load_fleet_config(args.fleet, overrides)
    if args.behavior == "encircle":
        fleet.check_ring(str(args.fleet or default_fleet_config_path()), args.robots)
    return fleet


def _settings(args: argparse.Namespace) -> Any:
    from qbotd.behaviors.fleet_modes import settings_from_config
    from qbotd.config.robot import load_robot_config

    fleet = _fleet(args)
    robot = load_robot_config(None)
    return settings_from_config(
        fleet.encircle, fleet.formation, robot.limits, robot.control.max_linear_mps,
        robot.control.search_rate_radps,
    )


def sim_command(args: argparse.Namespace) -> int:
    from qbotd.core.logsetup import configure

    configure("sim", "warning", stream=sys.stderr)  # stdout is for the metrics

    if args.behavior == "follow" and args.fast:
        raise CliError("qbotd sim follow needs the daemon engine (drop --fast)", exit_code=2)
    if args.settle >= args.duration:
        raise CliError(f"--settle {args.settle:g} s: metrics are taken after it, so it must be below --duration "
                       f"({args.duration:g} s)", exit_code=2)
    settings = _settings(args)
    names = {f"qbot{i + 1}" for i in range(args.robots)}
    if args.kill and not args.fast:
        raise CliError("--kill needs --fast (the daemon engine cannot take robots off yet)", exit_code=2)
    for k in args.kill:
        if k.robot not in names:
            raise CliError(f"--kill {k.robot}: no such robot (qbot1..qbot{args.robots})", exit_code=2)
    recording = args.record is not None or args.foxglove is not None
    if recording and (args.fast or args.runs > 1):
        raise CliError("--record/--foxglove record one run of the daemon engine (drop --fast and --runs)", exit_code=2)
    sink = None
    if recording:
        from qbotd.cli.telemetry_args import sink_from_args

        sink = sink_from_args(args, robot_id="fleet", encircle_radius_m=_fleet(args).encircle.radius_m,
                              metadata={"engine": "qbotd sim", "behavior": args.behavior, "seed": str(args.seed)})
    try:
        results = _runs(args, settings, sink)
    finally:
        if sink is not None:
            sink.close()
    out = results[0] if args.runs == 1 else _aggregate(results)
    if sink is not None:
        from qbotd.telemetry.build import describe

        out["telemetry"] = describe(sink)
    if args.json:
        print_json(out)
    else:
        _print_table(out)
        if sink is not None:
            print(f"recorded: {out['telemetry']}")
    return 0


def _runs(args: argparse.Namespace, settings: Any, sink: Any) -> list[dict[str, Any]]:
    """Run ``--runs`` simulations with consecutive seeds, with a progress bar on a TTY."""
    from qbotd.fleet.knowledge import JointSettings
    from qbotd.sim.fleet import FleetSim, SimOptions
    from qbotd.telemetry.progress import progress

    results: list[dict[str, Any]] = []
    single = args.runs == 1 and not args.fast
    bar = progress(args.duration if single else args.runs, f"sim {args.behavior}", json_mode=args.json,
                   unit="sim s" if single else "run")
    shown = [0.0]

    def on_sample(t_s: float) -> None:
        bar.update(t_s - shown[0])
        shown[0] = t_s

    est = _fleet(args).estimation
    joint = JointSettings(est.joint_odometry, est.joint_max_robots)
    with bar:
        for run in range(args.runs):
            opts = SimOptions(
                behavior=args.behavior, robots=args.robots, duration_s=args.duration, settle_s=args.settle,
                seed=args.seed + run, scenario=args.scenario, kills=tuple(args.kill), render=args.render,
                vision_noise=not args.no_noise, joint=joint,
            )
            try:
                if args.fast:
                    result = FleetSim(opts, settings).run()
                else:
                    from qbotd.sim.daemons import run_daemons

                    result = run_daemons(opts, _fleet(args), sink, on_sample if single else None)
                results.append(result.as_dict())
            except (KeyError, ValueError) as exc:
                raise CliError(f"qbotd sim: {exc}") from None
            if args.runs > 1 and not args.json:
                r = results[-1]
                print(f"seed {opts.seed}: collisions {r['collisions']}, min separation {r['min_separation_m']:.3f} m", file=sys.stderr)
            if not single:
                bar.update(1)
    return results


def _aggregate(results: list[dict[str, Any]]) -> dict[str, Any]:
    def worst(key: str, fn: Any) -> Any:
        vals = _values(results, key)
        return fn(vals) if vals else math.nan

    return {
        "runs": len(results),
        "seeds": [r["seed"] for r in results],
        "behavior": results[0]["behavior"],
        "robots": results[0]["robots"],
        "duration_s": results[0]["duration_s"],
        "settle_s": results[0]["settle_s"],
        "collisions": sum(r["collisions"] for r in results),
        "runs_with_collisions": sum(1 for r in results if r["collisions"]),
        "min_separation_m": worst("min_separation_m", min),
        "min_target_distance_m": worst("min_target_distance_m", min),
        "radius_error_rms_m": worst("radius_error_rms_m", max),
        "spacing_error_max_deg": worst("spacing_error_max_deg", max),
        "target_estimate_error_rms_m": worst("target_estimate_error_rms_m", max),
        "realtime_factor": worst("realtime_factor", min),
        "radius_error_rms_m_mean": _mean(results, "radius_error_rms_m"),
        "spacing_error_max_deg_mean": _mean(results, "spacing_error_max_deg"),
        "runs_within_encircle_targets": sum(1 for r in results if _within_encircle_targets(r)),
    }


ENCIRCLE_TARGETS = {"radius_error_rms_m": 0.05, "spacing_error_max_deg": 5.0, "target_estimate_error_rms_m": 0.05}
"""Issue 6's moving-ball targets (plus no collision): what ``runs_within_encircle_targets`` counts."""


def _within_encircle_targets(r: dict[str, Any]) -> bool:
    return r["behavior"] == "encircle" and r["collisions"] == 0 and all(
        isinstance(r[k], (int, float)) and r[k] <= limit for k, limit in ENCIRCLE_TARGETS.items()
    )


def _values(results: list[dict[str, Any]], key: str) -> list[float]:
    """``key`` of every run that has a number for it (NaN = not measured, e.g. no estimate)."""
    return [r[key] for r in results if isinstance(r[key], (int, float)) and not math.isnan(r[key])]


def _mean(results: list[dict[str, Any]], key: str) -> float:
    vals = _values(results, key)
    return sum(vals) / len(vals) if vals else math.nan


def _print_table(out: dict[str, Any]) -> None:
    settle = out.get("settle_s")
    rows = [
        ("radius error RMS", "radius_error_rms_m", "m", f"after {settle} s"),
        ("spacing error max", "spacing_error_max_deg", "deg", f"after {settle} s"),
        ("min separation", "min_separation_m", "m", "whole run"),
        ("min distance to target", "min_target_distance_m", "m", "whole run"),
        ("collisions", "collisions", "", "robot-robot + robot-target"),
        ("formation error RMS", "formation_error_rms_m", "m", f"after {settle} s"),
        ("target estimate error RMS", "target_estimate_error_rms_m", "m", f"after {settle} s"),
        ("realtime factor", "realtime_factor", "x", ""),
    ]
    print(f"{out['behavior']}: {out['robots']} robots, {out['duration_s']} s simulated")
    for label, key, unit, note in rows:
        value = out.get(key)
        text = f"{value:.3f}" if isinstance(value, float) else str(value)
        print(f"  {label:<26} {text:>9} {unit:<4} {note}")
