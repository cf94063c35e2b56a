"""``qbotd bench serial``: Kobuki parser throughput and command latency on a pseudo-terminal.

1. Parser throughput (one core, no I/O): a stream of default 77-byte feedback packets from the
   simulated Kobuki (driving an arc, so encoders, clock and gyro change every packet), fed in
   64-byte chunks like an FTDI adapter delivers them.  Three levels: framing only; framing +
   decoding every sub-payload; framing + decoding + odometry/battery/safety — the base's whole
   per-packet work.  Reported as packets/s and as a multiple of the base's 50 Hz stream
   (target ≥ 100×).
2. Command latency: the production :class:`~qbotd.drivers.qbot2.base.KobukiBase` on the simulated
   Kobuki's pty, the simulated base in a child process.  Each control tick calls ``set_velocity``
   with a value distinct from the previous tick's; the latency is from the call to the moment the
   simulated base's reader thread has read the Base Control carrying that value (time.monotonic in
   both processes, same machine).  Target: p99 ≤ 2 ms.  Also reported: the driver's own share,
   from the call until ``set_velocity`` returned (the bytes handed to the pty by ``write(2)``).
"""

from __future__ import annotations

import argparse
import asyncio
import os
import platform
import time
from typing import Any


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser("serial", help="Kobuki parser throughput and command latency (pty)")
    p.add_argument("--packets", type=int, default=20000, help="feedback packets parsed per level (default 20000)")
    p.add_argument("--commands", type=int, default=500, help="timed control ticks (default 500)")
    p.add_argument("--rate", type=float, default=100.0, help="control ticks per second (default 100)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=_run)


def _stream(packets: int) -> bytes:
    from qbotd.worldio.kobuki_pty import SimulatedKobuki

    sim = SimulatedKobuki()
    sim.body.command_body(0.3, 0.8)
    return b"".join(sim.advance(0.02) for _ in range(packets))


def _throughput(stream: bytes, packets: int, level: str) -> float:
    from qbotd.codecs import kobuki as pr
    from qbotd.drivers.qbot2.base import battery_state, safety_state
    from qbotd.drivers.qbot2.odometry import KobukiOdometry, OdometryParams

    parser = pr.PacketParser()
    odom = KobukiOdometry(OdometryParams(wheel_base_m=0.235))
    chunks = [stream[i : i + 64] for i in range(0, len(stream), 64)]
    found = 0
    t0 = time.perf_counter()
    for k, chunk in enumerate(chunks):
        for payload in parser.feed(chunk):
            found += 1
            if level == "framing":
                continue
            fb = pr.decode_feedback(payload)
            if level == "full" and fb.basic is not None:
                o = odom.update(fb.basic, fb.inertial, k * 0.0131)
                battery_state(fb.basic)
                safety_state(fb.basic, o.stamp_s)
    elapsed = time.perf_counter() - t0
    if found != packets:
        from qbotd.cli.common import CliError

        raise CliError(f"parser found {found} of {packets} packets")
    return packets / elapsed


async def _latency(commands: int, rate_hz: float) -> tuple[list[float], list[float]]:
    """Per tick: seconds from the ``set_velocity`` call to the arrival of its Base Control at the
    base (−1 = never), and seconds until the call returned (its ``write(2)`` on the pty done).

    The simulated base runs in a child process (``python -m qbotd.worldio.kobuki_pty
    --log-commands``) so its reader thread does not wait for this process's GIL; both sides stamp
    with ``time.monotonic`` (CLOCK_MONOTONIC, system-wide).
    """
    import subprocess
    import sys

    from qbotd.cli.common import CliError
    from qbotd.core.robot import DriverLimits
    from qbotd.drivers.qbot2.base import KobukiBase

    proc = subprocess.Popen(
        [sys.executable, "-m", "qbotd.worldio.kobuki_pty", "--log-commands"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )
    assert proc.stdout is not None
    stdout = proc.stdout
    received: list[tuple[int, float]] = []

    def reader() -> None:
        for line in stdout:
            parts = line.split()
            if len(parts) == 4 and parts[0] == "command":
                received.append((int(parts[2]), float(parts[1])))

    ticks: list[tuple[int, float]] = []
    calls: list[float] = []
    try:
        first = await asyncio.to_thread(stdout.readline)
        if " on " not in first:
            raise CliError(f"simulated Kobuki did not start: {first.strip()!r}")
        device = first.split(" on ", 1)[1].split()[0]
        thread = asyncio.get_running_loop().run_in_executor(None, reader)
        # Acceleration limit out of the way so each tick's value goes out unchanged and can be
        # recognised at the far end; the write path is the production one.
        base = KobukiBase(device, DriverLimits(command_timeout_s=1.0, max_linear_accel_mps2=1e4))
        await base.start()
        try:
            period = 1.0 / rate_hz
            for k in range(commands):
                speed_mm_s = 100 + k % 2  # distinct from the previous tick's
                t0 = time.monotonic()
                await base.set_velocity(speed_mm_s / 1000.0, 0.0)
                calls.append(time.monotonic() - t0)
                ticks.append((speed_mm_s, t0))
                await asyncio.sleep(period)
            await asyncio.sleep(0.2)
        finally:
            await base.close()
    finally:
        proc.terminate()
        proc.wait(5.0)
    await thread
    latencies = []
    for k, (speed, t0) in enumerate(ticks):
        until = ticks[k + 2][1] if k + 2 < len(ticks) else float("inf")
        hits = [t for s, t in received if s == speed and t0 <= t < until]
        latencies.append(min(hits) - t0 if hits else -1.0)
    return latencies, calls


def _run(args: argparse.Namespace) -> int:
    import numpy as np

    from qbotd.cli.common import CliError, print_json

    if args.packets < 100 or args.commands < 20 or not 1.0 <= args.rate <= 1000.0:
        raise CliError("need --packets >= 100, --commands >= 20, 1 <= --rate <= 1000")
    stream = _stream(args.packets)
    throughput = {level: _throughput(stream, args.packets, level) for level in ("framing", "decode", "full")}
    latencies, calls = asyncio.run(_latency(args.commands, args.rate))
    call_ms = np.asarray(calls) * 1000.0
    lost = sum(1 for x in latencies if x < 0)
    ms = np.asarray([x for x in latencies if x >= 0]) * 1000.0
    if ms.size == 0:
        raise CliError("no command reached the simulated base")
    model = ""
    try:
        with open("/proc/cpuinfo") as f:
            model = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), "")
    except OSError:
        pass
    result = {
        "packets": args.packets,
        "packet_bytes": len(stream) // args.packets,
        "throughput_pps": throughput,
        "throughput_x_50hz": {k: v / 50.0 for k, v in throughput.items()},
        "commands": args.commands,
        "commands_lost": lost,
        "latency_median_ms": float(np.median(ms)),
        "latency_p99_ms": float(np.percentile(ms, 99)),
        "latency_max_ms": float(ms.max()),
        "write_median_ms": float(np.median(call_ms)),
        "write_p99_ms": float(np.percentile(call_ms, 99)),
        "nproc": os.cpu_count(),
        "cpu": model or platform.processor() or platform.machine(),
        "python": platform.python_version(),
    }
    if args.json:
        print_json(result)
        return 0
    print(f"parser, {result['packet_bytes']}-byte feedback packets in 64-byte chunks ({args.packets} packets):")
    for level, pps in throughput.items():
        print(f"  {level:8s} {pps:10.0f} packets/s = {pps / 50.0:7.0f}x the 50 Hz stream")
    print(f"command latency set_velocity -> bytes read by the pty base ({args.commands} ticks at {args.rate:g} Hz):")
    print(f"  median {result['latency_median_ms']:.3f} ms  p99 {result['latency_p99_ms']:.3f} ms  max {result['latency_max_ms']:.3f} ms  lost {lost}")
    print(f"  of which set_velocity -> write(2) done: median {result['write_median_ms']:.3f} ms  p99 {result['write_p99_ms']:.3f} ms")
    print(f"machine: {result['nproc']} cpu, {result['cpu']}, python {result['python']}")
    return 0
