"""``qbotd bench mesh`` (state latency between daemon-like processes) and ``qbotd bench sim``
(realtime factors of the fleet simulator).

bench mesh: ``--procs`` processes (``python -m qbotd.mesh.standalone``), each a full mesh node
(CURVE by default) publishing at 20 Hz on loopback; every receiver records receive time − stamp
on the machine's monotonic clock for every state it accepts.  Reports p50/p99/max over all pairs.

bench sim: the fleet simulator's realtime factor for the three configurations of issue 6 (3 robots
geometric sensor, 3 robots rendered + vision at 30 Hz, 50 robots geometric).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from qbotd.cli.common import CliError, positive_float, print_json


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser("mesh", help="mesh state latency between N processes on loopback")
    p.add_argument("--procs", type=int, default=10)
    p.add_argument("--duration", type=positive_float, default=10.0, metavar="S")
    p.add_argument("--security", choices=["curve", "plain"], default="curve")
    p.add_argument("--discovery", action="store_true",
                   help="no endpoints in the fleet file: every process binds random ports and finds the others by beacons")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=mesh_command)
    s: argparse.ArgumentParser = sub.add_parser("sim", help="realtime factors of qbotd sim")
    s.add_argument("--duration", type=positive_float, default=20.0, metavar="S", help="simulated seconds per case")
    s.add_argument("--only", choices=["geometric3", "rendered3", "geometric50"], action="append", default=[])
    s.add_argument("--json", action="store_true")
    s.set_defaults(handler=sim_command)


def _machine() -> dict[str, Any]:
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpus": os.cpu_count(), "cpu": model, "python": platform.python_version(),
            "load_1min": os.getloadavg()[0]}


def mesh_command(args: argparse.Namespace) -> int:
    from qbotd.mesh import keys
    from qbotd.mesh.standalone import free_ports

    ids = [f"bench{i}" for i in range(args.procs)]
    with tempfile.TemporaryDirectory(prefix="qbotd-bench-mesh-") as tmp:
        root = Path(tmp)
        ports = free_ports(2 * len(ids))
        # The fleet check wants a ring wide enough for N robots; the mesh does not care.
        radius_m = max(1.0, 0.2 * args.procs)
        text = [f'[mesh]\nsecurity = "{args.security}"\nrate_hz = 20.0\n[encircle]\nradius_m = {radius_m}\n']
        if args.discovery:  # its own UDP port (a free TCP port number is as good as any) and fleet name
            text.append(f'[discovery]\nenabled = true\nallow_plain = true\nport = {ports[0]}\n'
                        f'fleet_name = "{root.name[-32:]}"\ninterval_s = 0.5\n')
        for i, rid in enumerate(ids):
            pub, router = ("*", "*") if args.discovery else (ports[2 * i], ports[2 * i + 1])
            text.append(f'[[robots]]\nid = "{rid}"\npub = "tcp://127.0.0.1:{pub}"\nrouter = "tcp://127.0.0.1:{router}"\n')
        fleet = root / "fleet.toml"
        fleet.write_text("\n".join(text))
        if args.security == "curve":
            keys.generate(root / "keys", ids)
        # Files, not pipes: nobody reads during the run, and a child whose ~64 KiB pipe is full
        # blocks in the write (its event loop stalls, the latency tail grows, lines get torn).
        outs = [(root / f"{rid}.out").open("w") for rid in ids]
        errs = [(root / f"{rid}.err").open("w") for rid in ids]
        procs = [
            subprocess.Popen(
                [sys.executable, "-m", "qbotd.mesh.standalone", "--fleet", str(fleet), "--id", rid,
                 "--report-s", "1.0", "--latencies"],
                stdout=out, stderr=err, text=True,
            )
            for rid, out, err in zip(ids, outs, errs)
        ]
        try:
            time.sleep(args.duration + 3.0)  # ~3 s to start and connect; the first report is discarded
        finally:
            for p in procs:
                p.send_signal(signal.SIGTERM)
            for p in procs:
                p.wait(timeout=20)
            for f in [*outs, *errs]:
                f.close()
        outputs = [(root / f"{rid}.out").read_text() for rid in ids]
        broken = [(rid, p.returncode) for rid, p in zip(ids, procs) if p.returncode not in (0, -signal.SIGTERM)]
        if broken:
            rid, code = broken[0]
            last = ((root / f"{rid}.err").read_text().strip().splitlines() or ["no output"])[-1]
            raise CliError(f"bench mesh: {len(broken)} of {len(procs)} mesh processes failed ({rid} exit {code}: {last})")
    samples: list[float] = []
    dropped = 0
    cpu_s = wall_s = 0.0
    received = 0
    for out in outputs:
        reports = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
        statuses = [r for r in reports if r.get("event") == "status"]
        for r in statuses[2:]:  # skip start-up (slow joiners, connection set-up)
            samples.extend(r["latency_ms"])
            dropped += sum(r["dropped"].values())
        if len(statuses) > 3:  # process CPU (all threads) per state received, over the same reports
            cpu_s += statuses[-1]["cpu_s"] - statuses[1]["cpu_s"]
            received += statuses[-1]["received"] - statuses[1]["received"]
            wall_s += len(statuses) - 2
    samples.sort()
    if not samples:
        raise CliError(f"bench mesh: no state was received in {args.duration:g} s (peers never connected?)")

    def pct(q: float) -> float:
        return samples[min(len(samples) - 1, int(q * len(samples)))] if samples else float("nan")

    result = {
        "procs": args.procs, "rate_hz": 20.0, "security": args.security, "discovery": args.discovery,
        "samples": len(samples),
        "latency_p50_ms": pct(0.5), "latency_p99_ms": pct(0.99), "latency_max_ms": samples[-1] if samples else None,
        "dropped": dropped, "machine": _machine(),
        "cpu_us_per_state": 1e6 * cpu_s / received if received else None,
        "cpu_cores": cpu_s / wall_s * len(outputs) if wall_s else None,
    }
    if args.json:
        print_json(result)
    else:
        print(f"mesh: {args.procs} processes at 20 Hz ({args.security}), {len(samples)} samples: "
              f"p50 {result['latency_p50_ms']:.3f} ms, p99 {result['latency_p99_ms']:.3f} ms, "
              f"max {result['latency_max_ms']:.3f} ms, dropped {dropped}; "
              f"CPU {result['cpu_us_per_state'] or math.nan:.0f} µs per state received, "
              f"{result['cpu_cores'] or math.nan:.2f} cores for all processes; load {result['machine']['load_1min']:.1f}")
    return 0


def sim_command(args: argparse.Namespace) -> int:
    from qbotd.sim.fleet import FleetSim, SimOptions

    cases = {
        "geometric3": SimOptions(robots=3, duration_s=args.duration, settle_s=0.0),
        "rendered3": SimOptions(robots=3, duration_s=min(args.duration, 10.0), settle_s=0.0, render=True),
        "geometric50": SimOptions(robots=50, duration_s=min(args.duration, 10.0), settle_s=0.0),
    }
    chosen = args.only or list(cases)
    out: dict[str, Any] = {"machine": _machine()}
    for name in chosen:
        load = os.getloadavg()[0]
        cpu0 = time.process_time()
        r = FleetSim(cases[name]).run()
        cpu_s = time.process_time() - cpu0  # includes building the sim; shows what the wall clock lost to other jobs
        out[name] = {"realtime_factor": r.realtime_factor, "simulated_s": r.duration_s, "wall_s": r.wall_s,
                     "cpu_s": cpu_s, "cpu_realtime_factor": r.duration_s / cpu_s, "load_1min": load,
                     "collisions": r.collisions}
        if not args.json:
            print(f"{name:<12} {r.realtime_factor:7.2f}x real time ({r.duration_s:g} s simulated in {r.wall_s:.2f} s; "
                  f"CPU {cpu_s:.2f} s = {r.duration_s / cpu_s:.2f}x; load {load:.1f})")
    if args.json:
        print_json(out)
    return 0
