"""A daemon-like mesh process: one :class:`MeshNode` publishing a scripted pose, nothing else.

``python -m qbotd.mesh.standalone --fleet FILE --id ROBOT`` joins the mesh and prints one JSON line
per peer event (``joined``/``rejoined``/``lost``) and, every ``--report-s``, a status line with the
peers alive, drop counters (states and, with discovery, beacons), the peers' PUB endpoints it
subscribes to and the state latency it measured (receive time − stamp, both on the
machine's monotonic clock).  Used by the multi-process tests and ``qbotd bench mesh``; SIGTERM or
SIGINT stops it cleanly (sockets closed with linger 0, context terminated).  Logs go to stderr, so
stdout holds nothing but those JSON lines.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import signal
import sys
import time
from pathlib import Path

from qbotd.config.fleet import load_fleet_config
from qbotd.core.logsetup import configure
from qbotd.mesh.keys import resolve_keys_dir
from qbotd.mesh.node import LocalState, MeshNode
from qbotd.mesh.schema import State


def free_ports(n: int) -> list[int]:
    """``n`` currently free TCP ports on 127.0.0.1 (for test and benchmark fleets)."""
    import socket

    socks = [socket.socket() for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def _emit(payload: dict[str, object]) -> None:
    sys.stdout.write(json.dumps(payload) + "\n")
    sys.stdout.flush()


async def main_async(args: argparse.Namespace) -> int:
    configure(args.id, "info", stream=sys.stderr)  # stdout carries only the JSON lines
    fleet = load_fleet_config(args.fleet)
    keys_dir = resolve_keys_dir(Path(args.fleet), fleet)
    phase = sum(map(ord, args.id)) % 628 / 100.0

    def local() -> LocalState:
        t = time.monotonic()
        a = phase + 0.2 * t
        return LocalState(t, math.cos(a), math.sin(a), a, 0.2, 0.2, mode="standalone", point_ahead_m=0.08)

    node = MeshNode(args.id, fleet, keys_dir=keys_dir, state=local, clock=time.monotonic)
    latencies: list[float] = []

    def on_state(state: State, now_s: float) -> None:
        latencies.append(time.monotonic() - state.stamp_s)

    node.listeners.append(on_state)
    await node.start()
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    runner = asyncio.create_task(node.run())
    _emit({"event": "started", "id": args.id, "pub": node.pub_endpoint, "router": node.router_endpoint})
    seen_events = 0
    next_report = loop.time() + args.report_s
    try:
        while not stop.is_set():
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), 0.05)
            for t, peer, kind in node.stats.events[seen_events:]:
                _emit({"event": kind, "peer": peer, "t_s": t})
            seen_events = len(node.stats.events)
            if loop.time() >= next_report:
                next_report += args.report_s
                lat = sorted(latencies)
                latencies.clear()
                _emit({
                    "event": "status",
                    "alive": [p.robot_id for p in node.peers.alive(node.now())],
                    "dropped": dict(node.inbox.dropped),
                    "beacons": None if node.discovery is None else {
                        "sent": node.discovery.sent, "accepted": node.discovery.filter.accepted,
                        "dropped": dict(node.discovery.filter.dropped),
                    },
                    "pub_endpoints": node.pub_endpoints,
                    "received": node.stats.received,
                    "cpu_s": time.process_time(),
                    "samples": len(lat),
                    "latency_ms": [x * 1000 for x in lat] if args.latencies else [],
                    "latency_p99_ms": lat[min(len(lat) - 1, int(0.99 * len(lat)))] * 1000 if lat else None,
                })
    finally:
        runner.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await runner
        await node.stop()
        _emit({"event": "stopped", "id": args.id})
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(prog="python -m qbotd.mesh.standalone")
    parser.add_argument("--fleet", required=True)
    parser.add_argument("--id", required=True)
    parser.add_argument("--report-s", type=float, default=0.5)
    parser.add_argument("--latencies", action="store_true", help="include every latency sample in status lines")
    args = parser.parse_args()
    return asyncio.run(main_async(args))


if __name__ == "__main__":
    sys.exit(main())
