"""``qbotd bench faults``: attack the daemon as a careful tester would, and time the stop.

Each attack (issue #18) runs a fault that could move the robot against the real daemon — ``qbotd
run --driver qbot2`` on the pty Kobuki simulator, or an in-process daemon in the fake world — and
reports ``wheels_zero_s``: from the fault to the base reading a zero command (the pty Kobuki's
reader thread stamps each command it reads with ``time.monotonic``, the same clock as the fault's
stamp; in the fake world the base's stop/zero call is stamped).  ``null`` where the safe reaction
is, by design, to keep going (``keeps_going`` says why).  ``ok`` is the attack's own verdict.

Attacks are a registry (:data:`ATTACKS`, :func:`attack`): one function per fault, so a new fault
(e.g. a hung Kinect once capture runs in a child process) is one decorated function here.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import platform
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

TARGET_S = 0.3
"""The issue's target for ``wheels_zero_s``."""


@dataclass(frozen=True, slots=True)
class AttackResult:
    name: str
    wheels_zero_s: float | None
    ok: bool
    detail: str

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "wheels_zero_s": self.wheels_zero_s, "ok": self.ok, "detail": self.detail}


@dataclass(frozen=True, slots=True)
class Attack:
    name: str
    item: str
    """The issue item it reproduces."""
    run: Callable[[BenchContext], AttackResult]
    keeps_going: str = ""
    """Why the wheels are not meant to stop for this one ("" = they must, within the target)."""


ATTACKS: dict[str, Attack] = {}


def attack(name: str, item: str, keeps_going: str = "") -> Callable[[Callable[[BenchContext], AttackResult]], Callable[[BenchContext], AttackResult]]:
    """Register an attack function under ``name``."""

    def register_fn(fn: Callable[[BenchContext], AttackResult]) -> Callable[[BenchContext], AttackResult]:
        if name in ATTACKS:
            raise ValueError(f"attack {name!r} registered twice")
        ATTACKS[name] = Attack(name, item, fn, keeps_going)
        return fn

    return register_fn


@dataclass(slots=True)
class BenchContext:
    workdir: Path
    tries: int = 20
    log: Callable[[str], None] = lambda _msg: None
    counter: list[int] = field(default_factory=lambda: [0])

    def fresh_dir(self, name: str) -> Path:
        self.counter[0] += 1
        path = self.workdir / f"{self.counter[0]:02d}-{name}"
        path.mkdir()
        return path


# ---------------------------------------------------------------------------------------- helpers


class KobukiDaemon:
    """``qbotd run --driver qbot2 --camera none`` on a fresh pty Kobuki, with a socket client."""

    def __init__(self, workdir: Path, *extra: str, stdout: int | IO[bytes] | None = None, robot_id: str = "qbot1") -> None:
        from qbotd.worldio.kobuki_pty import SimulatedKobuki

        self.sim = SimulatedKobuki()
        self.sim.start()
        self.socket_path = workdir / "q.sock"
        self.log_path = workdir / "daemon.log"
        out: int | IO[bytes] = stdout if stdout is not None else self.log_path.open("wb")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "qbotd", "run", "--driver", "qbot2", "--serial", self.sim.device,
             "--camera", "none", "--socket", str(self.socket_path), "--robot-id", robot_id, *extra],
            stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
        )
        self._driving = threading.Event()
        self._drive_thread: threading.Thread | None = None

    def request(self, cmd: str, timeout_s: float = 2.0, **fields: Any) -> dict[str, Any] | None:
        """One request; ``None`` when the daemon does not answer (frozen, dead, refused)."""
        try:
            with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
                s.settimeout(timeout_s)
                s.connect(str(self.socket_path))
                s.sendall((json.dumps({"cmd": cmd, **fields}) + "\n").encode())
                data = b""
                while not data.endswith(b"\n"):
                    chunk = s.recv(65536)
                    if not chunk:
                        return None
                    data += chunk
            reply: dict[str, Any] = json.loads(data)
            return reply
        except (OSError, ValueError):
            return None

    def wait(self, what: Callable[[dict[str, Any]], bool], timeout_s: float = 20.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"the daemon exited with {self.proc.returncode}")
            reply = self.request("status")
            if reply is not None and reply.get("ok") and what(reply["result"]):
                return dict(reply["result"])
            time.sleep(0.05)
        raise RuntimeError("the daemon did not reach the expected state")

    def start_driving(self, linear_mps: float = 0.3) -> None:
        """Manual mode, and keep asking for ``linear_mps`` every 0.1 s (as ``qbotd drive`` does)
        until the base is at speed; the requests go on (in a thread) until :meth:`stop_driving`."""
        self.wait(lambda s: s["ready"])
        reply = self.request("mode", mode="manual")
        if reply is None or not reply.get("ok"):
            raise RuntimeError(f"manual mode refused: {reply}")
        self._driving.set()

        def keep() -> None:
            while self._driving.is_set():
                self.request("drive", timeout_s=0.3, linear_mps=linear_mps, angular_radps=0.0)
                time.sleep(0.1)

        self._drive_thread = threading.Thread(target=keep, daemon=True)
        self._drive_thread.start()
        deadline = time.monotonic() + 10.0
        while not self.moving():
            if time.monotonic() > deadline:
                raise RuntimeError("the base never reached speed")
            time.sleep(0.02)

    def moving(self) -> bool:
        last = self.sim.last_base_control()
        return last is not None and last.speed_mm_s >= 200

    def stop_driving(self) -> None:
        self._driving.clear()
        if self._drive_thread is not None:
            self._drive_thread.join(2.0)

    def zero_after(self, t0: float, timeout_s: float = 5.0) -> float | None:
        """Seconds from ``t0`` (time.monotonic) to the first zero Base Control read after it."""
        from qbotd.codecs import kobuki as p

        deadline = time.monotonic() + timeout_s
        while True:
            for c in self.sim.base_controls():
                if c.arrival_s > t0 and c.command == p.BaseControl(0, 0):
                    return c.arrival_s - t0
            if time.monotonic() > deadline:
                return None
            time.sleep(0.005)

    def close(self) -> None:
        self.stop_driving()
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.proc.pid, signal.SIGCONT)
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.sim.stop()


@contextlib.contextmanager
def kobuki_daemon(ctx: BenchContext, name: str, *extra: str, stdout: int | IO[bytes] | None = None) -> Iterator[KobukiDaemon]:
    d = KobukiDaemon(ctx.fresh_dir(name), *extra, stdout=stdout)
    try:
        yield d
    finally:
        d.close()


def _verdict(name: str, zero_s: float | None, detail: str, limit_s: float = TARGET_S) -> AttackResult:
    ok = zero_s is not None and zero_s <= limit_s
    shown = "never" if zero_s is None else f"{zero_s * 1000.0:.0f} ms"
    return AttackResult(name, zero_s, ok, f"{detail}; zero command after {shown} (limit {limit_s * 1000.0:.0f} ms)")


def _percentile(values: list[float], q: float) -> float:
    import numpy as np

    return float(np.percentile(np.asarray(values), q))


# ------------------------------------------------------------------------------- item 1: serial


def _serial_corruption(ctx: BenchContext, name: str, kind: str) -> AttackResult:
    with kobuki_daemon(ctx, name) as d:
        d.start_driving()
        t0 = time.monotonic()
        d.sim.set_corrupt(kind)
        zero = d.zero_after(t0)
        status = d.wait(lambda s: s["base"]["link"] != "up", 5.0)
        refused = d.request("drive", linear_mps=0.3, angular_radps=0.0)
        late = [c.command for c in d.sim.base_controls() if zero is not None and c.arrival_s > t0 + zero + 0.05]
        only_stops = all(c.speed_mm_s == 0 for c in late if hasattr(c, "speed_mm_s"))
        result = _verdict(name, zero, f"{kind} stream: link {status['base']['link']}, drive refused: "
                                      f"{refused is not None and not refused.get('ok')}, only stops after: {only_stops}")
        return AttackResult(name, result.wheels_zero_s, result.ok and only_stops, result.detail)


@attack("serial_bad_checksums", "1")
def serial_bad_checksums(ctx: BenchContext) -> AttackResult:
    return _serial_corruption(ctx, "serial_bad_checksums", "checksum")


@attack("serial_truncated_packets", "1")
def serial_truncated_packets(ctx: BenchContext) -> AttackResult:
    return _serial_corruption(ctx, "serial_truncated_packets", "truncate")


@attack("serial_noise", "1")
def serial_noise(ctx: BenchContext) -> AttackResult:
    return _serial_corruption(ctx, "serial_noise", "noise")


# ----------------------------------------------------------------------- item 2: dead / frozen


def _spread(name: str, times: list[float | None], what: str) -> AttackResult:
    measured = [t for t in times if t is not None]
    missed = len(times) - len(measured)
    if not measured:
        return AttackResult(name, None, False, f"{what}: no zero command in {len(times)} tries")
    p99 = _percentile(measured, 99)
    detail = (f"{what}, {len(times)} tries: p50 {_percentile(measured, 50) * 1000:.0f} ms, "
              f"p99 {p99 * 1000:.0f} ms, max {max(measured) * 1000:.0f} ms, missed {missed}; wheels_zero_s = p99")
    return AttackResult(name, p99, missed == 0 and p99 <= TARGET_S, detail)


@attack("daemon_sigkill", "2")
def daemon_sigkill(ctx: BenchContext) -> AttackResult:
    times: list[float | None] = []
    for k in range(ctx.tries):
        with kobuki_daemon(ctx, f"daemon_sigkill-{k}") as d:
            d.start_driving()
            d.stop_driving()
            d.request("drive", linear_mps=0.3, angular_radps=0.0)
            t0 = time.monotonic()
            d.proc.kill()
            times.append(d.zero_after(t0))
            d.proc.wait()
        ctx.log(f"  daemon_sigkill try {k + 1}/{ctx.tries}: {times[-1]}")
    return _spread("daemon_sigkill", times, "SIGKILL while driving at 0.3 m/s (the guard sees its pipe close)")


@attack("daemon_sigstop", "2")
def daemon_sigstop(ctx: BenchContext) -> AttackResult:
    times: list[float | None] = []
    with kobuki_daemon(ctx, "daemon_sigstop") as d:
        for k in range(ctx.tries):
            d.start_driving()
            d.stop_driving()
            d.request("drive", linear_mps=0.3, angular_radps=0.0)
            t0 = time.monotonic()
            os.kill(d.proc.pid, signal.SIGSTOP)
            times.append(d.zero_after(t0))
            os.kill(d.proc.pid, signal.SIGCONT)
            d.wait(lambda s: s["base"]["link"] == "up")
            ctx.log(f"  daemon_sigstop try {k + 1}/{ctx.tries}: {times[-1]}")
    return _spread("daemon_sigstop", times, "SIGSTOP while driving at 0.3 m/s (the guard sees the heartbeat stop)")


# -------------------------------------------------------------------------- item 3: blocked log


@attack("stdout_blocked", "3")
def stdout_blocked(ctx: BenchContext) -> AttackResult:
    read_end, write_end = os.pipe()  # nobody ever reads read_end
    try:
        with kobuki_daemon(ctx, "stdout_blocked", "--log-level", "debug", stdout=write_end) as d:
            os.close(write_end)
            write_end = -1
            d.start_driving()
            d.stop_driving()
            for i in range(1500):  # ~2 log lines each: far more than the 64 KiB pipe holds
                d.request("mode", timeout_s=0.5, mode="stop" if i % 2 else "manual")
            d.request("mode", mode="manual")
            d.start_driving()
            d.stop_driving()
            t0 = time.monotonic()
            answered = d.request("mode", mode="stop")
            zero = d.zero_after(t0)
            status = d.request("status")
            dropped = status["result"]["log"]["dropped"] if status and status.get("ok") else None
            return _verdict("stdout_blocked", zero, f"stdout a full pipe nobody reads; `mode stop` answered: "
                                                    f"{answered is not None and bool(answered.get('ok'))}, log lines dropped: {dropped}")
    finally:
        os.close(read_end)
        if write_end >= 0:
            os.close(write_end)


# ---------------------------------------------------------------------- items 4, 5: the camera


AHEAD_SCENARIO = """\
name = "bench-faults"
[room]
min_x_m = -3.0
min_y_m = -3.0
max_x_m = 8.0
max_y_m = 3.0
[[robots]]
name = "qbot1"
x_m = 0.0
y_m = 0.0
theta_deg = 0.0
[target]
color = [235, 205, 30]
motion = { kind = "static", x_m = 3.5, y_m = 0.0 }
"""


def _camera_fault(ctx: BenchContext, name: str, fault: str, limit_s: float, why: str) -> AttackResult:
    """The in-process daemon (fake world, real time, vision in its thread) following a ball 3.5 m
    ahead at speed; the camera then misbehaves.  Stamped: the base's first stop/zero command."""
    from qbotd.config.robot import load_robot_config
    from qbotd.daemon.app import Daemon, DaemonOptions
    from qbotd.drivers.fake.driver import FakeDriver

    scenario = ctx.fresh_dir(name) / "scenario.toml"
    scenario.write_text(AHEAD_SCENARIO)
    config = load_robot_config(None, [("fake.scenario", str(scenario))])

    async def main() -> AttackResult:
        driver = FakeDriver(config)
        daemon = Daemon(config, driver, options=DaemonOptions(serve_socket=False))
        zeros: list[float] = []
        base: Any = driver.base
        set_velocity, stop = base.set_velocity, base.stop

        async def recording_set(linear_mps: float, angular_radps: float) -> None:
            if linear_mps == 0.0 and angular_radps == 0.0:
                zeros.append(time.monotonic())
            await set_velocity(linear_mps, angular_radps)

        async def recording_stop() -> None:
            zeros.append(time.monotonic())
            await stop()

        base.set_velocity, base.stop = recording_set, recording_stop
        task = asyncio.create_task(daemon.run())
        try:
            deadline = time.monotonic() + 30.0
            while not (daemon.mode == "follow" and daemon.last_command.linear_mps > 0.15):
                if task.done() or time.monotonic() > deadline:
                    return AttackResult(name, None, False, f"never followed at speed (mode {daemon.mode}, "
                                                           f"command {daemon.last_command.linear_mps:.2f} m/s)")
                await asyncio.sleep(0.01)
            camera: Any = driver.camera
            t0 = time.monotonic()
            camera.inject_fault(fault)
            while not [z for z in zeros if z > t0] and time.monotonic() < t0 + 5.0:
                await asyncio.sleep(0.002)
            after = [z for z in zeros if z > t0]
            zero = after[0] - t0 if after else None
            await asyncio.sleep(0.1)
            cause = daemon.machine.fault_reason if daemon.machine is not None else ""
            return _verdict(name, zero, f"{why}; mode {daemon.mode} ({cause})", limit_s)
        finally:
            await daemon.stop()
            with contextlib.suppress(Exception):
                await asyncio.wait_for(task, 5.0)

    return asyncio.run(main())


@attack("camera_repeats_frame", "4")
def camera_repeats_frame(ctx: BenchContext) -> AttackResult:
    from qbotd.config.robot import CameraSection

    n = CameraSection().max_invalid_frames
    return _camera_fault(ctx, "camera_repeats_frame", "repeat", TARGET_S,
                         f"the same frame (seq, stamp) again at 30 Hz ({n} in a row = a camera fault)")


@attack("camera_invalid_frames", "5")
def camera_invalid_frames(ctx: BenchContext) -> AttackResult:
    from qbotd.config.robot import CameraSection

    n = CameraSection().max_invalid_frames
    return _camera_fault(ctx, "camera_invalid_frames", "invalid", TARGET_S, f"only invalid frames ({n} in a row = a camera fault)")


# ---------------------------------------------------------------------- item 6: unbounded timing


@attack("config_unbounded_timing", "6", keeps_going="nothing moves: the daemon refuses to start (exit 2)")
def config_unbounded_timing(ctx: BenchContext) -> AttackResult:
    cases = [("modes.manual_command_expiry_s", "1e9"), ("modes.detection_timeout_s", "1e9"), ("camera.rate_hz", "0.0001")]
    refused = []
    for key, value in cases:
        proc = subprocess.run(
            [sys.executable, "-m", "qbotd", "run", "--driver", "qbot2", "--serial", "/dev/null",
             "--camera", "none", "--socket", str(ctx.workdir / "never.sock"), "--set", f"{key}={value}"],
            capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL,
        )
        refused.append(proc.returncode == 2 and key in proc.stderr)
    detail = ", ".join(f"{k}={v}: {'refused' if r else 'ACCEPTED'}" for (k, v), r in zip(cases, refused))
    return AttackResult("config_unbounded_timing", None, all(refused), detail)


# ------------------------------------------------------------------------------ items 7, 8: mesh


def _fleet(ctx: BenchContext, name: str, ids: list[str]) -> Path:
    from qbotd.mesh import keys
    from qbotd.mesh.standalone import free_ports

    root = ctx.fresh_dir(name)
    ports = free_ports(2 * len(ids))
    lines = ['[mesh]\nsecurity = "curve"\npeer_timeout_s = 0.5\nkeys_dir = "keys"\n']
    for i, rid in enumerate(ids):
        lines.append(f'[[robots]]\nid = "{rid}"\npub = "tcp://127.0.0.1:{ports[2 * i]}"\nrouter = "tcp://127.0.0.1:{ports[2 * i + 1]}"\n')
    path = root / "fleet.toml"
    path.write_text("\n".join(lines))
    keys.generate(root / "keys", ids, force=True)
    return path


class _MeshProcess:
    def __init__(self, fleet: Path, robot_id: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "qbotd.mesh.standalone", "--fleet", str(fleet), "--id", robot_id, "--report-s", "0.1"],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, stdin=subprocess.DEVNULL,
        )
        self.events: list[tuple[float, dict[str, Any]]] = []
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with contextlib.suppress(ValueError):
                self.events.append((time.monotonic(), json.loads(line)))

    def wait(self, what: Callable[[dict[str, Any]], bool], timeout_s: float, after: float = 0.0) -> float | None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for t, event in list(self.events):
                if t >= after and what(event):
                    return t
            time.sleep(0.01)
        return None

    def close(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


class _FlippingRelay:
    """TCP relay publisher → subscriber that flips one byte once armed (it holds no keys)."""

    def __init__(self, upstream_port: int) -> None:
        self.listener = socket.socket()
        self.listener.bind(("127.0.0.1", 0))
        self.listener.listen()
        self.port = int(self.listener.getsockname()[1])
        self.upstream_port = upstream_port
        self.armed = threading.Event()
        self.flipped_at: float | None = None
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                down, _ = self.listener.accept()
                up = socket.create_connection(("127.0.0.1", self.upstream_port))
            except OSError:
                with contextlib.suppress(NameError, OSError):
                    down.close()
                if self.listener.fileno() < 0:
                    return
                continue
            threading.Thread(target=self._pump, args=(up, down, True), daemon=True).start()
            threading.Thread(target=self._pump, args=(down, up, False), daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket, corrupt: bool) -> None:
        with contextlib.suppress(OSError):
            while data := src.recv(65536):
                if corrupt and self.armed.is_set() and self.flipped_at is None and len(data) > 16:
                    data = data[:-5] + bytes([data[-5] ^ 0x01]) + data[-4:]
                    self.flipped_at = time.monotonic()
                dst.sendall(data)
        for s in (src, dst):
            s.close()


@attack("mesh_corrupted_frame", "7", keeps_going="a lost peer is not a wheel fault: fleet modes fall back to detection on their own")
def mesh_corrupted_frame(ctx: BenchContext) -> AttackResult:
    fleet = _fleet(ctx, "mesh_corrupted_frame", ["qbot1", "qbot2"])
    text = fleet.read_text()
    block = text[text.index('id = "qbot2"'):]
    real = block.split('pub = "', 1)[1].split('"', 1)[0]
    relay = _FlippingRelay(int(real.rsplit(":", 1)[1]))
    via = fleet.with_name("fleet-qbot1.toml")
    via.write_text(text.replace(real, f"tcp://127.0.0.1:{relay.port}"))
    one, two = _MeshProcess(via, "qbot1"), _MeshProcess(fleet, "qbot2")
    try:
        if one.wait(lambda e: e.get("event") == "status" and e.get("alive") == ["qbot2"], 20) is None:
            return AttackResult("mesh_corrupted_frame", None, False, "qbot1 never heard qbot2")
        relay.armed.set()
        deadline = time.monotonic() + 10
        while relay.flipped_at is None and time.monotonic() < deadline:
            time.sleep(0.01)
        if relay.flipped_at is None:
            return AttackResult("mesh_corrupted_frame", None, False, "the relay saw no traffic to corrupt")
        back = one.wait(lambda e: e.get("event") == "rejoined" and e.get("peer") == "qbot2", 20, after=relay.flipped_at)
        if back is None:
            return AttackResult("mesh_corrupted_frame", None, False, "one flipped byte: qbot2 never came back")
        return AttackResult("mesh_corrupted_frame", None, True,
                            f"one byte flipped by a keyless relay: the link was dropped and re-dialled, "
                            f"qbot2 heard again after {back - relay.flipped_at:.2f} s (peer_timeout_s 0.5)")
    finally:
        one.close()
        two.close()
        relay.listener.close()


@attack("command_clock_ahead", "8", keeps_going="no motion involved: the point is that a later stop is obeyed")
def command_clock_ahead(ctx: BenchContext) -> AttackResult:
    from qbotd.config.fleet import load_fleet_config
    from qbotd.mesh.node import MeshNode

    fleet = _fleet(ctx, "command_clock_ahead", ["qbot1", "qbot2"])
    receiver = _MeshProcess(fleet, "qbot1")

    async def send(skew_s: float) -> bool:
        real_ns, real_time = time.time_ns, time.time
        time.time_ns = lambda: real_ns() + int(skew_s * 1e9)
        time.time = lambda: real_time() + skew_s
        try:
            node = MeshNode("qbot2", load_fleet_config(fleet), keys_dir=fleet.parent / "keys", listen_only=True)
            await node.start()
        finally:
            time.time_ns, time.time = real_ns, real_time
        try:
            ack = await node.send_command("qbot1", "ping", timeout_s=3.0)
            return ack is not None and ack.ok
        finally:
            await node.stop()

    try:
        if receiver.wait(lambda e: e.get("event") == "started", 20) is None:
            return AttackResult("command_clock_ahead", None, False, "receiver did not start")
        ahead = asyncio.run(send(60.0))
        later = [asyncio.run(send(0.0)) for _ in range(2)]
        ok = ahead and all(later)
        return AttackResult("command_clock_ahead", None, ok,
                            f"a command from a sender 60 s ahead answered: {ahead}; the next two with the right clock answered: {later}")
    finally:
        receiver.close()


# --------------------------------------------------------------------------- item 12: the socket


@attack("socket_idle_clients", "12")
def socket_idle_clients(ctx: BenchContext) -> AttackResult:
    with kobuki_daemon(ctx, "socket_idle_clients") as d:
        d.start_driving()
        d.stop_driving()
        held = []
        try:
            for i in range(20):
                s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
                s.connect(str(d.socket_path))
                if i % 4 == 0:
                    s.sendall(b'{"cmd": "ping"}\n')  # keep-alive clients, not only idle ones
                held.append(s)
            time.sleep(0.1)
            d.request("drive", linear_mps=0.3, angular_radps=0.0)
            t0 = time.monotonic()
            answered = d.request("mode", mode="stop")  # a new connection while 20 are held
            zero = d.zero_after(t0)
            proc = subprocess.run(  # and the operator's real command gets in too
                [sys.executable, "-m", "qbotd", "mode", "stop", "--socket", str(d.socket_path)],
                capture_output=True, text=True, timeout=30, stdin=subprocess.DEVNULL,
            )
        finally:
            for s in held:
                s.close()
        result = _verdict("socket_idle_clients", zero, f"20 idle/keep-alive clients held; `mode stop` on a new connection "
                                                       f"answered: {answered is not None and bool(answered.get('ok'))}; "
                                                       f"`qbotd mode stop` exit {proc.returncode}")
        return AttackResult(result.name, result.wheels_zero_s, result.ok and proc.returncode == 0, result.detail)


# ------------------------------------------------------------------------ item 15: Kinect hang


@attack("kinect_hang", "15")
def kinect_hang(ctx: BenchContext) -> AttackResult:
    """The Kinect capture process SIGSTOPped while driving (qbotd/bench/kinect_hang.py): the zero
    command comes after ``camera.frame_timeout_s`` (0.5 s: a silent camera is known silent only
    then), above the 0.3 s target by that setting, and the daemon must recover by itself."""
    from qbotd.cli.bench.kinect_hang import kinect_hang_attack

    r = kinect_hang_attack(ctx.fresh_dir("kinect_hang"))
    return AttackResult(r["name"], r["wheels_zero_s"], r["ok"], r["detail"])


# -------------------------------------------------------------------------------------- command


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser("faults", help="attack the daemon (issue #18) and time the wheels' stop")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--tries", type=int, default=20, help="tries for the SIGKILL/SIGSTOP attacks (default 20)")
    p.add_argument("--only", action="append", default=[], metavar="NAME", help=f"run only these (repeatable): {', '.join(ATTACKS)}")
    p.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    from qbotd.cli.common import CliError, print_json
    from qbotd.core.logsetup import configure

    configure("bench-faults", "warning", stream=sys.stderr)  # stdout is for the report
    unknown = [n for n in args.only if n not in ATTACKS]
    if unknown:
        raise CliError(f"unknown attack(s) {', '.join(unknown)} (known: {', '.join(ATTACKS)})", exit_code=2)
    if not 1 <= args.tries <= 1000:
        raise CliError("--tries must be between 1 and 1000", exit_code=2)
    names = args.only or list(ATTACKS)
    workdir = Path(tempfile.mkdtemp(prefix="qbotd-faults-", dir="/tmp"))  # short: AF_UNIX paths
    def log(msg: str) -> None:
        if not args.json:
            print(msg, file=sys.stderr, flush=True)

    ctx = BenchContext(workdir, tries=args.tries, log=log)
    results = []
    try:
        for name in names:
            log(f"{name} …")
            t0 = time.monotonic()
            try:
                result = ATTACKS[name].run(ctx)
            except Exception as exc:  # an attack that cannot run is a failed attack, reported
                result = AttackResult(name, None, False, f"the attack itself failed: {type(exc).__name__}: {exc}")
            entry = {**result.as_dict(), "item": ATTACKS[name].item, "keeps_going": ATTACKS[name].keeps_going,
                     "took_s": round(time.monotonic() - t0, 1)}
            results.append(entry)
            log(f"  {'ok  ' if result.ok else 'FAIL'} {result.detail}")
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    report = {
        "attacks": results,
        "machine": {"nproc": os.cpu_count(), "cpu": platform.processor() or platform.machine(),
                    "python": platform.python_version(), "load_1m": os.getloadavg()[0]},
    }
    if args.json:
        print_json(report)
    else:
        for r in results:
            zero = "  —  " if r["wheels_zero_s"] is None else f"{r['wheels_zero_s'] * 1000:5.0f} ms"
            print(f"{'ok  ' if r['ok'] else 'FAIL'} {r['name']:26s} {zero}  {r['detail']}")
    return 0 if all(r["ok"] for r in results) else 1
