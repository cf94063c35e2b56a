"""``qbotd track``: simulate trajectory tracking (seed §5.3) and report/plot it."""

from __future__ import annotations

import argparse
from typing import Any

from qbotd.cli.common import (
    CliError,
    add_config_options,
    finite_float,
    positive_float,
    print_json,
    robot_config_from_args,
)


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "track",
        help="simulate trajectory tracking (circle / figure-8, DFL / linear / nonlinear)",
        description="Closed-loop trajectory tracking on the fake robot's kinematics at the daemon's control rate.",
    )
    p.add_argument("--trajectory", choices=("circle", "figure8"), default="circle")
    p.add_argument("--controller", choices=("dfl", "linear", "nonlinear"), default="dfl")
    p.add_argument("--duration", type=positive_float, default=40.0, metavar="S", help="simulated seconds (default 40)")
    p.add_argument("--rate", type=float, default=None, metavar="HZ", help="control rate (default control.rate_hz, 50)")
    p.add_argument("--center", type=finite_float, nargs=2, default=(0.0, 0.0), metavar=("X", "Y"))
    p.add_argument("--radius", type=float, default=1.0, metavar="R", help="trajectory radius R, m (default 1)")
    p.add_argument("--gamma", type=float, default=None, metavar="G", help="rate γ, rad/s (default 0.5 circle, 0.25 figure-8)")
    p.add_argument("--start", type=finite_float, nargs=3, default=None, metavar=("X", "Y", "THETA"), help="start pose, m m rad (default the seed's 1.5 1.5 π/2)")
    p.add_argument("--chamber-radius", type=float, default=None, metavar="R", help="circular wall around the centre, m")
    p.add_argument("--transient", type=float, default=None, metavar="S", help="RMS window starts here (default duration/2)")
    p.add_argument("--zeta", type=float, default=None, help="damping ζ in (0, 1) (default control.tracking_zeta)")
    p.add_argument("--a", type=float, default=None, help="natural frequency a > 0, rad/s (default control.tracking_a_radps)")
    p.add_argument("--b", type=float, default=None, help="nonlinear gain b > 0 (default control.tracking_b)")
    p.add_argument("--no-accel-limits", action="store_true", help="ideal actuators (the seed's kinematic model)")
    p.add_argument("--no-zoh-compensation", action="store_true", help="evaluate the law at t instead of the period's midpoint")
    p.add_argument("--reference", action="store_true", help="also integrate the continuous-time loop with solve_ivp")
    p.add_argument("--plot", default=None, metavar="OUT.png", help="write path and speed figures (seed Figs 3–10)")
    p.add_argument(
        "--attraction",
        action="store_true",
        help="instead of one run: start the linear and nonlinear laws from the 26 initial errors of the box "
        "(±1 m, ±1 m, ±π/2) and report which converge (final error < 1 cm)",
    )
    p.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    add_config_options(p)
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from qbotd.behaviors.trajectories import SEED_START, make_trajectory
    from qbotd.core.geometry import Pose2D
    from qbotd.sim.track import TrackConfig, metrics, plot, run_continuous, run_discrete

    config = robot_config_from_args(args)
    control = config.control
    rate = control.rate_hz if args.rate is None else args.rate
    try:
        trajectory = make_trajectory(args.trajectory, tuple(args.center), args.radius, args.gamma)
        track = TrackConfig(
            trajectory,
            args.controller,
            duration_s=args.duration,
            rate_hz=rate,
            start=Pose2D(*(SEED_START if args.start is None else args.start)),
            limits=config.limits,
            accel_limits=not args.no_accel_limits,
            zoh_compensation=not args.no_zoh_compensation,
            chamber_radius_m=args.chamber_radius,
            transient_s=args.transient,
            zeta=control.tracking_zeta if args.zeta is None else args.zeta,
            a_radps=control.tracking_a_radps if args.a is None else args.a,
            b=control.tracking_b if args.b is None else args.b,
        )
    except ValueError as exc:
        raise CliError(str(exc), exit_code=2) from None
    if args.attraction:
        return _attraction(track, args)
    result = run_discrete(track)
    reference = run_continuous(track) if args.reference else None
    report = metrics(track, result, reference)
    if args.plot:
        try:
            report["plots"] = [str(p) for p in plot(track, result, args.plot, reference)]
        except OSError as exc:
            raise CliError(f"{args.plot}: cannot write figures: {exc.strerror or exc}") from None
    if args.json:
        print_json(report)
    else:
        _print_text(report)
    return 0


def _attraction(track: Any, args: argparse.Namespace) -> int:
    from qbotd.sim.track import region_of_attraction

    report = region_of_attraction(track, continuous=args.reference)
    if args.json:
        print_json(report)
        return 0
    print(f"{report['trajectory']}: {report['starts']} initial errors in (±1 m, ±1 m, ±π/2), {report['loop']}, {report['duration_s']:g} s")
    for name, group in report["controllers"].items():
        print(f"  {name:9s} converged from {group['converged']}/{report['starts']}")
        for e1, e2, e3, final in group["failed"]:
            print(f"    not from e = ({e1:+.1f} m, {e2:+.1f} m, {e3:+.2f} rad): final error {final:.3f} m")
    return 0


def _print_text(report: dict[str, Any]) -> None:
    conv = report["convergence_time_s"]
    print(f"{report['trajectory']} / {report['controller']} at {report['rate_hz']:g} Hz for {report['duration_s']:g} s")
    print(f"  rms error {report['rms_error_m']:.3g} m over t in {report['rms_window_s']}, max {report['max_error_m']:.3g} m, final {report['final_error_m']:.3g} m")
    print(f"  converged (< 1 cm for good) at {'never' if conv is None else f'{conv:.2f} s'}")
    print(f"  saturated {100 * report['saturated_fraction']:.1f} % of steps, max wheel {report['max_wheel_speed_mps']:.3f} m/s (limit {report['wheel_limit_mps']:g})")
    if not report["feasible"]:
        print(f"  INFEASIBLE: {report['feasibility']['reason']}")
    if "min_wall_clearance_m" in report:
        print(f"  wall clearance {report['min_wall_clearance_m']:.3f} m{' — CONTACT' if report['wall_contact'] else ''}")
    if "reference_max_deviation_m" in report:
        print(f"  vs solve_ivp: max deviation {report['reference_max_deviation_m']:.3g} m")
        if "reference_note" in report:
            print(f"  ({report['reference_note']})")
    for path in report.get("plots", []):
        print(f"  wrote {path}")
