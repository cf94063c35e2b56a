"""``qbotd bench fleet-stop``: ``qbotd fleet stop`` against N real daemon processes on loopback.

``qbotd world`` + N ``qbotd run --driver fake --fleet-mode encircle`` (CURVE mesh, operator key),
robots in a grid searching for, then encircling, a ball circling among them, so the bases move
(robots already standing still when the stop is sent are counted in ``still_before``).  Each trial sends
the fleet stop the way ``qbotd fleet stop`` does (:func:`qbotd.cli.fleet.broadcast`: all robots
at once, resent every ``--retry`` until acked) while this process polls the world server's
ground truth; a robot's *standstill* is the first poll after which its pose no longer changes
(≤ 1 mm and 0.1° between polls) — the base's own braking included.  Reported: per-robot
standstill and ack latencies after the first send (p50, p99, max over robots × trials), robots
that never acked or never stood still.  ``--net SPEC`` impairs every robot's mesh node
(the test hook, states and commands alike; acks are not impaired).  Then ``resume`` and the
next trial.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from qbotd.cli.common import CliError, positive_float, positive_int, print_json


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "fleet-stop", help="qbotd fleet stop against N daemon processes: time until every base stands still")
    p.add_argument("--robots", type=positive_int, default=10)
    p.add_argument("--trials", type=positive_int, default=5)
    p.add_argument("--net", default="", metavar="SPEC", help="impair every robot's mesh node, e.g. loss=0.2")
    p.add_argument("--retry", type=positive_float, default=0.1, metavar="S", help="resend interval (default 0.1 s)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=fleet_stop_command)


def _scenario(n: int) -> str:
    side = math.ceil(math.sqrt(n))
    lines = ['name = "grid"', "[room]", "min_x_m = -6.0", "min_y_m = -6.0", "max_x_m = 6.0", "max_y_m = 6.0"]
    for i in range(n):
        x, y = -2.0 + 1.2 * (i % side), -2.0 + 1.2 * (i // side)
        lines += ["[[robots]]", f'name = "qbot{i + 1}"', f"x_m = {x}", f"y_m = {y}", f"theta_deg = {30.0 * i}"]
    centre = -2.0 + 0.6 * (side - 1)
    lines += ["[target]", f'motion = {{ kind = "circle", x_m = {centre}, y_m = {centre}, radius_m = 0.5, speed_mps = 0.3 }}']
    return "\n".join(lines) + "\n"


class _Poller(threading.Thread):
    """World ground truth as fast as the server answers: (wall time, poses)."""

    def __init__(self, fp: Any) -> None:
        super().__init__(daemon=True)
        self.fp = fp
        self.samples: list[tuple[float, dict[str, tuple[float, float, float]]]] = []
        self.running = True

    def run(self) -> None:
        async def loop() -> None:
            from qbotd.worldio.client import WorldClient, WorldLinkError

            client = WorldClient(self.fp.world_endpoint, timeout_s=1.0)
            try:
                while self.running:
                    try:
                        st = await client.status()
                    except (WorldLinkError, OSError):
                        await asyncio.sleep(0.01)
                        continue
                    self.samples.append((time.time(), {k: (p.x_m, p.y_m, p.theta_rad) for k, p in st.poses.items()}))
                    await asyncio.sleep(0.005)
            finally:
                client.close()

        asyncio.run(loop())


def _still_after(samples: list[tuple[float, dict[str, tuple[float, float, float]]]], robot: str) -> float | None:
    """The wall time of the first sample after which ``robot``'s pose no longer changes."""
    moving_until: float | None = None
    for (t0, a), (t1, b) in zip(samples, samples[1:]):
        pa, pb = a.get(robot), b.get(robot)
        if pa is None or pb is None:
            continue
        if math.dist(pa[:2], pb[:2]) > 1e-3 or abs(pa[2] - pb[2]) > math.radians(0.1):
            moving_until = t1
    return moving_until if moving_until is not None else (samples[0][0] if samples else None)


def _pct(values: list[float], q: float) -> float:
    if not values:
        return math.nan
    s = sorted(values)
    return s[min(len(s) - 1, max(0, math.ceil(q * len(s)) - 1))]


def fleet_stop_command(args: argparse.Namespace) -> int:
    import sys

    from qbotd.core.logsetup import configure

    configure("bench", "warning", stream=sys.stderr)  # stdout is for the numbers
    from qbotd.cli.fleet import broadcast
    from qbotd.config.fleet import load_fleet_config
    from qbotd.daemon.control_socket import request
    from qbotd.mesh.keys import resolve_keys_dir
    from qbotd.sim.processes import OPERATOR, FleetProcesses

    robots = [f"qbot{i + 1}" for i in range(args.robots)]
    run_dir = Path(tempfile.mkdtemp(prefix="qbotd-bench-stop-"))
    (run_dir / "grid.toml").write_text(_scenario(args.robots))
    env = {"QBOTD_TEST_NET": args.net} if args.net else {}
    fp = FleetProcesses(run_dir / "run", robots=robots, scenario=str(run_dir / "grid.toml"), fleet_mode="encircle",
                        robot_env=env)
    standstill_ms: list[float] = []
    ack_ms: list[float] = []
    unacked = never_still = still_before = 0
    trials: list[dict[str, Any]] = []
    try:
        fp.start()
        fleet = load_fleet_config(fp.fleet_path)
        keys_dir = resolve_keys_dir(fp.fleet_path, fleet)
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline:
            modes = []
            for r in robots:
                try:
                    modes.append(request(fp.run_dir / f"{r}.sock", {"cmd": "status"}, timeout_s=2.0).get("result", {}).get("mode"))
                except Exception:  # not up yet
                    modes.append(None)
            if all(m is not None and m not in ("startup", "fault") for m in modes):
                break
            time.sleep(0.5)
        else:
            raise CliError(f"bench fleet-stop: the daemons did not all start within 120 s (logs in {fp.run_dir})")
        for trial in range(args.trials):
            time.sleep(2.0)  # moving again (detection turns, encircle drives)
            poller = _Poller(fp)
            poller.start()
            time.sleep(0.3)
            token, rows = asyncio.run(broadcast(fleet, keys_dir, OPERATOR, "stop", robots, 3.0, args.retry))
            time.sleep(1.5)
            poller.running = False
            poller.join(timeout=5.0)
            sent = rows[0]["sent_wall_s"]
            samples = [s for s in poller.samples if s[0] >= sent - 0.2]
            per: dict[str, Any] = {}
            before = [x for x in poller.samples if x[0] < sent]
            for row in rows:
                r = row["robot"]
                if _still_after(before, r) == (before[0][0] if before else None):
                    still_before += 1
                still = _still_after(samples, r)
                late = None if still is None or still >= samples[-1][0] - 0.5 else max(0.0, 1000.0 * (still - sent))
                per[r] = {"ack_ms": row["ack_ms"], "standstill_ms": late, "attempts": row["attempts"], "ok": row["ok"]}
                if row["ack_ms"] is None or not row["ok"]:
                    unacked += 1
                else:
                    ack_ms.append(row["ack_ms"])
                if late is None:
                    never_still += 1
                else:
                    standstill_ms.append(late)
            trials.append({"trial": trial, "token": token, "polls": len(samples), "robots": per})
            if not args.json:
                worst = max((math.inf if v["standstill_ms"] is None else v["standstill_ms"]) for v in per.values())
                print(f"trial {trial}: slowest standstill {worst:.0f} ms, acks {sum(v['ok'] for v in per.values())}/{len(per)}",
                      file=sys.stderr)
            asyncio.run(broadcast(fleet, keys_dir, OPERATOR, "resume", robots, 3.0, args.retry))
    finally:
        fp.close()
    out = {
        "robots": args.robots, "trials": args.trials, "net": args.net or "none", "retry_s": args.retry,
        "standstill_ms": {"p50": _pct(standstill_ms, 0.5), "p99": _pct(standstill_ms, 0.99), "max": max(standstill_ms, default=math.nan)},
        "ack_ms": {"p50": _pct(ack_ms, 0.5), "p99": _pct(ack_ms, 0.99), "max": max(ack_ms, default=math.nan)},
        "unacked": unacked, "never_still": never_still, "still_before": still_before, "load_avg": os.getloadavg(), "per_trial": trials,
    }
    if args.json:
        print_json(out)
    else:
        print(json.dumps({k: v for k, v in out.items() if k != "per_trial"}, indent=1))
    return 0 if unacked == 0 and never_still == 0 else 1
