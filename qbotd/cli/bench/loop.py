"""``qbotd bench loop``: the daemon's timing and footprint, measured on real ``qbotd run`` processes.

Each run starts ``qbotd run --driver fake`` (single-robot scenario, camera at 30 Hz, control at
50 Hz, vision in its worker thread) with a ``NOTIFY_SOCKET`` bound here, and measures:

* start → READY=1: from spawning the process to the notify datagram (startup passed);
* frame → wheel command latency: the daemon's own histogram (frame received from the camera →
  the command computed from it sent to the base), read over the control socket;
* control-loop period jitter: |period − 20 ms| of the periodic ticks, from the same status;
* resident memory: ``VmRSS``/``VmHWM`` of the daemon process from ``/proc``;
* SIGTERM → exit.

The fake camera renders its frames in the same process (a worker thread), so the numbers include
that load — on a robot the Kinect driver thread takes its place.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

TARGETS = {"latency_ms_p99": 5.0, "jitter_ms_p99": 2.0, "rss_mb": 150.0, "ready_s": 2.0}


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser("loop", help="daemon latency, loop jitter, memory and start-up time")
    p.add_argument("--duration", type=float, default=15.0, help="seconds to measure the running daemon (default 15)")
    p.add_argument("--starts", type=int, default=3, help="how many start-to-READY measurements (default 3)")
    p.add_argument("--scenario", default="single", help="fake world scenario (default single)")
    p.add_argument(
        "--rt-priority", type=int, default=0, metavar="N",
        help="run the daemons SCHED_FIFO at priority N like the systemd unit (needs CAP_SYS_NICE; 0 = normal)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=bench_loop)


def _vm_kib(pid: int, key: str) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return float(line.split()[1])
    return float("nan")


class _Run:
    """One ``qbotd run`` subprocess with its notify socket and control socket."""

    def __init__(self, workdir: Path, index: int, scenario: str, rt_priority: int = 0) -> None:
        self.notify_path = workdir / f"notify{index}"
        self.sock_path = workdir / f"q{index}.sock"
        self.notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.notify.bind(str(self.notify_path))
        env = {**os.environ, "NOTIFY_SOCKET": str(self.notify_path)}
        self.t0 = time.monotonic()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "qbotd", "run", "--driver", "fake", "--scenario", scenario,
             "--socket", str(self.sock_path), "--log-level", "warning"],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            preexec_fn=(lambda: os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))) if rt_priority else None,
        )

    def wait_ready(self, timeout_s: float = 30.0) -> float:
        deadline = self.t0 + timeout_s
        while time.monotonic() < deadline:
            self.notify.settimeout(max(0.01, deadline - time.monotonic()))
            try:
                data = self.notify.recv(4096)
            except TimeoutError:
                break
            if b"READY=1" in data.split(b"\n"):
                return time.monotonic() - self.t0
        raise RuntimeError("the daemon did not send READY=1 within 30 s")

    def status(self) -> dict[str, Any]:
        from qbotd.daemon.control_socket import request

        reply = request(self.sock_path, {"cmd": "status"})
        result: dict[str, Any] = reply["result"]
        return result

    def stop(self) -> float:
        t0 = time.monotonic()
        self.proc.send_signal(signal.SIGTERM)
        code = self.proc.wait(10)
        took = time.monotonic() - t0
        self.notify.close()
        if code != 0:
            raise RuntimeError(f"qbotd run exited {code} on SIGTERM")
        return took

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)
        self.notify.close()


def measure(duration_s: float, starts: int, scenario: str, rt_priority: int = 0) -> dict[str, Any]:
    ready: list[float] = []
    stops: list[float] = []
    with tempfile.TemporaryDirectory(prefix="qbotd-bench-", dir="/tmp") as tmp:
        workdir = Path(tmp)
        for i in range(max(1, starts) - 1):
            run = _Run(workdir, i, scenario, rt_priority)
            try:
                ready.append(run.wait_ready())
                stops.append(run.stop())
            finally:
                run.kill()
        run = _Run(workdir, starts, scenario, rt_priority)
        try:
            ready.append(run.wait_ready())
            time.sleep(duration_s)
            status = run.status()
            rss_kib = _vm_kib(run.proc.pid, "VmRSS")
            hwm_kib = _vm_kib(run.proc.pid, "VmHWM")
            stops.append(run.stop())
        finally:
            run.kill()
    loop = status["loop"]
    camera = status["camera"]
    return {
        "latency_ms_p50": loop["latency_ms_p50"],
        "latency_ms_p99": loop["latency_ms_p99"],
        "latency_samples": loop["latency_samples"],
        "jitter_ms_p99": loop["jitter_ms_p99"],
        "jitter_ms_max": loop["jitter_ms_max"],
        "loop_rate_hz": loop["measured_rate_hz"],
        "deadline_misses": loop["deadline_misses"],
        "periodic_ticks": loop["periodic_ticks"],
        "vision_frames": camera["processed"],
        "vision_rate_hz": camera["processed"] / status["uptime_s"] if status["uptime_s"] > 0 else 0.0,
        "dropped_frames": camera["dropped_frames"],
        "rss_mb": rss_kib / 1024.0,
        "rss_peak_mb": hwm_kib / 1024.0,
        "ready_s_median": statistics.median(ready),
        "ready_s_max": max(ready),
        "sigterm_exit_s_max": max(stops),
        "mode_at_end": status["mode"],
        "duration_s": duration_s,
        "scheduling": f"SCHED_FIFO {rt_priority}" if rt_priority else "SCHED_OTHER",
        "vision_ms_p99": camera["vision_ms_p99"],
        "frame_to_perception_ms_p99": camera["vision_latency_ms_p99"],
        "targets": TARGETS,
        "machine": {"nproc": os.cpu_count(), "cpu": _cpu_model(), "loadavg_1m": os.getloadavg()[0]},
    }


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def bench_loop(args: argparse.Namespace) -> int:
    from qbotd.cli.common import CliError, print_json

    if args.duration <= 0 or args.starts < 1:
        raise CliError("bench loop: --duration must be > 0 and --starts >= 1", exit_code=2)
    try:
        result = measure(args.duration, args.starts, args.scenario, args.rt_priority)
    except subprocess.SubprocessError as exc:
        raise CliError(f"bench loop: cannot start the daemon (--rt-priority needs CAP_SYS_NICE): {exc}") from None
    except (RuntimeError, OSError) as exc:
        raise CliError(f"bench loop: {exc}") from None
    if args.json:
        print_json(result)
        return 0
    rows = [
        ("frame → wheel command latency p99", f"{result['latency_ms_p99']:.2f} ms", f"≤ {TARGETS['latency_ms_p99']:g} ms"),
        ("control loop period jitter p99 (50 Hz)", f"{result['jitter_ms_p99']:.2f} ms", f"≤ {TARGETS['jitter_ms_p99']:g} ms"),
        ("resident memory", f"{result['rss_mb']:.0f} MB (peak {result['rss_peak_mb']:.0f})", f"≤ {TARGETS['rss_mb']:g} MB"),
        ("start → READY (median of runs)", f"{result['ready_s_median']:.2f} s (max {result['ready_s_max']:.2f})", f"≤ {TARGETS['ready_s']:g} s"),
        ("SIGTERM → exit (max)", f"{result['sigterm_exit_s_max']:.2f} s", "≤ 1 s"),
    ]
    for name, value, target in rows:
        print(f"{name:42s} {value:28s} target {target}")
    print(
        f"loop {result['loop_rate_hz']:.1f} Hz, {result['deadline_misses']} deadline misses in {result['periodic_ticks']} ticks; "
        f"vision {result['vision_rate_hz']:.1f} Hz, {result['dropped_frames']} dropped frames"
    )
    print(
        f"frame → perception p99 {result['frame_to_perception_ms_p99']:.2f} ms (pipeline p99 {result['vision_ms_p99']:.2f} ms); "
        f"scheduling {result['scheduling']}"
    )
    print(json.dumps(result["machine"]))
    return 0
