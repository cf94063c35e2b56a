"""``qbotd demo --out DIR``: the fleet for real — a world server and three robot daemons.

Starts ``qbotd world`` (the demo scenario: a ball circling at 0.3 m/s) and three
``qbotd run --driver fake --fleet … --fleet-mode encircle`` processes on loopback (CURVE mesh,
fresh keys in ``DIR``), shows progress from the world's ground truth, and at the end (``--duration``
or Ctrl-C) stops every process cleanly and prints a summary: radius and spacing error after the
settling time, minimum separation, collisions.  ``DIR`` keeps the logs, ``summary.json``,
``truth.csv``, ``truth.png`` and, when ``qbotd plot`` is available, per-robot plots of the
MCAP recordings.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from qbotd.cli.common import CliError, positive_float, print_json


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser("demo", help="world server + three robot daemons encircling a moving ball")
    p.add_argument("--out", type=Path, default=Path("demo-out"), metavar="DIR")
    p.add_argument("--duration", type=positive_float, default=60.0, metavar="S", help="world seconds to run (default 60)")
    p.add_argument("--settle", type=positive_float, default=25.0, metavar="S", help="summary metrics after this (default 25)")
    p.add_argument("--scenario", default="", metavar="FILE", help="scenario (default: the demo world)")
    p.add_argument("--robots", type=int, default=3)
    p.add_argument("--no-record", action="store_true", help="do not record MCAP telemetry")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(handler=demo_command)


def demo_command(args: argparse.Namespace) -> int:
    from qbotd.config.fleet import load_fleet_config
    from qbotd.sim.processes import SMALL_CAMERA, FleetProcesses

    if not 1 <= args.robots <= 6:
        raise CliError("--robots: 1 to 6 on one machine", exit_code=2)
    if args.settle >= args.duration:
        raise CliError(f"--settle {args.settle:g} s: the summary is taken after it, so it must be below --duration "
                       f"({args.duration:g} s)", exit_code=2)
    out: Path = args.out
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CliError(f"{out}: cannot create the output directory: {exc.strerror or exc}") from None
    robots = [f"qbot{i + 1}" for i in range(args.robots)]
    radius = load_fleet_config().encircle.radius_m
    fp = FleetProcesses(out, robots, scenario=args.scenario, extra_sets=SMALL_CAMERA)
    rows: list[tuple[float, float, float, float]] = []
    tracks: list[Any] = []  # the Snapshots, for the paths figure

    def say(text: str) -> None:
        if not args.json:
            print(text, file=sys.stderr, flush=True)

    interrupted = False

    def on_term(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt  # SIGTERM (systemd, CI) stops the demo like Ctrl-C: cleanly

    import signal

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        say(f"demo: world + {len(robots)} daemons on loopback, logs in {out}/")
        fp.start_world()
        fp.wait_world(20.0)
        if not args.no_record:
            replaced = _clear_recordings(out / "recordings", robots)
            if replaced:
                say(f"demo: replacing {replaced} recording file(s) of an earlier demo in {out / 'recordings'}/")
        for rid in robots:
            fp.start_robot(rid, () if args.no_record else ("--record", str(out / "recordings" / f"{rid}.mcap")))
        t_last = -math.inf
        while True:
            snap = fp.snapshot()
            if snap is not None:
                spacing, mean_r, sep = snap.ring(robots)
                rms = math.sqrt(sum((math.dist(snap.poses[r][:2], snap.target) - radius) ** 2 for r in robots) / len(robots))
                rows.append((snap.world_t_s, spacing, rms, sep))
                tracks.append(snap)
                if snap.world_t_s - t_last >= 2.0:
                    t_last = snap.world_t_s
                    say(f"  t={snap.world_t_s:5.1f} s  spacing error {spacing:5.1f} deg  radius error {rms:5.2f} m  "
                        f"min separation {sep:4.2f} m  collisions {_collisions(snap.collisions)}")
                if snap.world_t_s >= args.duration:
                    break
            for rid in robots:
                if not fp.alive(rid):
                    raise CliError(f"{rid} exited early; see {out / (rid + '.log')}")
            time.sleep(0.25)
    except KeyboardInterrupt:
        interrupted = True
        say("demo: interrupted, stopping every process")
    finally:
        signal.signal(signal.SIGTERM, previous)
        final = fp.snapshot() if "world" in fp.procs else None
        codes = fp.close()
    summary = _summary(rows, args.settle, final, codes, interrupted)
    _write_truth(out, rows)
    _write_paths(out, tracks, robots, radius, args.settle)
    summary["plots"] = _plots(out) if not args.no_record else []
    import json

    (out / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=True, default=str))
    if args.json:
        print_json(summary)
    else:
        _print_summary(summary, out)
    return 130 if interrupted else 0


def _collisions(counts: dict[str, int]) -> int:
    return counts.get("robot_robot", 0) + counts.get("robot_target", 0)


def _summary(rows: list[tuple[float, float, float, float]], settle: float, final: Any, codes: dict[str, int], interrupted: bool) -> dict[str, Any]:
    after = [r for r in rows if r[0] >= settle]
    return {
        "world_t_s": rows[-1][0] if rows else 0.0,
        "settle_s": settle,
        "spacing_error_max_deg": max((r[1] for r in after), default=math.nan),
        "radius_error_rms_m": math.sqrt(sum(r[2] ** 2 for r in after) / len(after)) if after else math.nan,
        "min_separation_m": min((r[3] for r in rows), default=math.nan),
        "collisions": _collisions(final.collisions) if final is not None else None,
        "collision_kinds": dict(final.collisions) if final is not None else {},
        "exit_codes": codes,
        "interrupted": interrupted,
    }


def _clear_recordings(folder: Path, robots: Sequence[str]) -> int:
    """Remove what an earlier demo recorded into ``folder`` for these robots (``qbot1.mcap`` and
    its rotated parts ``qbot1-001.mcap`` …): the recorder refuses to overwrite a recording, so a
    second ``make demo`` would otherwise stop at once.  Other files are left alone."""
    folder.mkdir(parents=True, exist_ok=True)
    removed = 0
    for rid in robots:
        for path in [folder / f"{rid}.mcap", *folder.glob(f"{rid}-[0-9][0-9][0-9].mcap")]:
            if path.is_file():
                path.unlink()
                removed += 1
    return removed


def _write_truth(out: Path, rows: list[tuple[float, float, float, float]]) -> None:
    with open(out / "truth.csv", "w") as f:
        f.write("world_t_s,spacing_error_deg,radius_error_rms_m,min_separation_m\n")
        for r in rows:
            f.write(",".join(f"{v:.4f}" for v in r) + "\n")
    if not rows:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = [r[0] for r in rows]
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for ax, k, label in zip(axes, (1, 2, 3), ("spacing error (deg)", "radius error RMS (m)", "min separation (m)")):
        ax.plot(t, [r[k] for r in rows])
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[2].axhline(0.45, color="r", linestyle="--", linewidth=0.8)
    axes[2].set_xlabel("world time (s)")
    fig.suptitle("qbotd demo: ground truth from the world server")
    fig.tight_layout()
    fig.savefig(out / "truth.png", dpi=100)
    plt.close(fig)


def _write_paths(out: Path, snaps: Sequence[Any], robots: Sequence[str], radius_m: float, settle_s: float) -> None:
    """``paths.png``: every robot's true path and the ball's, with the desired ring at the end."""
    if not snaps:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 7))
    ax.plot([s.target[0] for s in snaps], [s.target[1] for s in snaps], "k--", linewidth=1, label="ball")
    for rid in robots:
        pts = [s.poses[rid][:2] for s in snaps if rid in s.poses]
        settled = [s.poses[rid][:2] for s in snaps if rid in s.poses and s.world_t_s >= settle_s]
        line = ax.plot([p[0] for p in pts], [p[1] for p in pts], linewidth=0.8, alpha=0.5)[0]
        ax.plot([p[0] for p in settled], [p[1] for p in settled], color=line.get_color(), linewidth=1.5, label=rid)
        ax.plot(*pts[-1], "o", color=line.get_color())
    last = snaps[-1]
    ring = [(last.target[0] + radius_m * math.cos(a / 50 * math.tau), last.target[1] + radius_m * math.sin(a / 50 * math.tau)) for a in range(51)]
    ax.plot([p[0] for p in ring], [p[1] for p in ring], ":", color="grey", label=f"desired ring r = {radius_m} m (at the end)")
    ax.plot(*last.target, "ko")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"qbotd demo: true paths (bold after {settle_s:.0f} s)")
    fig.tight_layout()
    fig.savefig(out / "paths.png", dpi=100)
    plt.close(fig)


def _plots(out: Path) -> list[str]:
    made = []
    for mcap in sorted((out / "recordings").glob("*.mcap")):
        dest = out / "plots" / mcap.stem
        r = subprocess.run([sys.executable, "-m", "qbotd", "plot", str(mcap), "-o", str(dest)],
                           capture_output=True, text=True, timeout=120)
        if r.returncode == 0:
            made.append(str(dest))
    return made


def _print_summary(s: dict[str, Any], out: Path) -> None:
    print(f"demo summary ({s['world_t_s']:.0f} s of world time, metrics after {s['settle_s']:.0f} s):")
    print(f"  radius error RMS      {s['radius_error_rms_m']:.3f} m")
    print(f"  spacing error max     {s['spacing_error_max_deg']:.1f} deg")
    print(f"  min separation        {s['min_separation_m']:.3f} m")
    print(f"  collisions            {s['collisions']}  {s['collision_kinds']}")
    print(f"  exit codes            {s['exit_codes']}")
    print(f"  files                 {out}/summary.json, truth.csv, truth.png, paths.png")
    for path in sorted((out / "recordings").glob("*.mcap")):
        print(f"  recording             {path}")
    for path in s["plots"]:
        print(f"  plots                 {path}/")
