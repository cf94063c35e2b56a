"""``qbotd run`` as a real subprocess: systemd notify datagrams, signals, the client commands."""

from __future__ import annotations

import asyncio
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from qbotd import __version__
from qbotd.testing.checkout import REPO

PYTHON = sys.executable


class NotifyListener:
    """A NOTIFY_SOCKET as systemd binds it (AF_UNIX datagrams, path or abstract name), drained
    continuously by a thread like the service manager does — an unread datagram socket holds only
    ``net.unix.max_dgram_qlen`` (10) messages and the sender's further ones are dropped."""

    def __init__(self, address: str) -> None:
        self.address = address
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind("\0" + address[1:] if address.startswith("@") else address)
        self.sock.settimeout(0.1)
        self.messages: list[dict[str, str]] = []
        self._lock = threading.Lock()
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._drain, daemon=True)
        self._thread.start()

    def _drain(self) -> None:
        while not self._closed.is_set():
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            msg = dict(line.split("=", 1) for line in data.decode().splitlines() if "=" in line)
            with self._lock:
                self.messages.append(msg)

    def wait_for(self, key: str, timeout_s: float, value: str | None = None) -> dict[str, str]:
        deadline = time.monotonic() + timeout_s
        while True:
            with self._lock:
                for msg in self.messages:
                    if key in msg and (value is None or msg[key] == value):
                        return msg
            if time.monotonic() > deadline:
                raise AssertionError(f"no {key}={value or '*'} within {timeout_s} s; got {self.messages}")
            time.sleep(0.02)

    def close(self) -> None:
        self._closed.set()
        self._thread.join(2)
        self.sock.close()


def qbotd(*args: str, timeout: float = 20.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([PYTHON, "-m", "qbotd", *args], capture_output=True, text=True, timeout=timeout, cwd=REPO)


def start_run(sock: Path, *args: str, env: dict[str, str] | None = None, log: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [PYTHON, "-m", "qbotd", "run", "--socket", str(sock), *args],
        cwd=REPO,
        env={**os.environ, **(env or {})},
        stdout=log.open("wb"),
        stderr=subprocess.STDOUT,
    )


def status(sock: Path) -> dict[str, Any]:
    out = qbotd("status", "--json", "--socket", str(sock))
    assert out.returncode == 0, out.stderr
    result: dict[str, Any] = json.loads(out.stdout)
    return result


def wait_status(sock: Path, pred: Any, timeout_s: float) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    last: dict[str, Any] = {}
    while time.monotonic() < deadline:
        if sock.exists():
            last = status(sock)
            if pred(last):
                return last
        time.sleep(0.3)
    raise AssertionError(f"status never matched within {timeout_s} s; last: {last.get('mode')} {last.get('mode_cause')}")


def stop_process(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.kill()
        proc.wait(5)


@pytest.fixture
def short_tmp() -> Iterator[Path]:
    """A short directory for Unix sockets (sun_path is limited to 108 bytes)."""
    path = Path("/tmp") / f"qbotd-test-{uuid.uuid4().hex[:8]}"
    path.mkdir()
    yield path
    shutil.rmtree(path, ignore_errors=True)


@pytest.mark.slow
def test_sigterm_stops_the_wheels_in_a_shared_world(short_tmp: Path) -> None:
    """SIGTERM: exit 0, STOPPING=1, wheels zero.  Also the notify protocol (READY, WATCHDOG).

    The world runs in its own process, so its state after the daemon exits is the truth.  The
    daemon's watchdog timeout is raised to 2 s: wheels found stopped right after exit were
    stopped by the daemon's shutdown, not by the base's watchdog.
    """
    listener = NotifyListener(str(short_tmp / "notify"))
    world = subprocess.Popen(
        [PYTHON, "-m", "qbotd", "world", "--scenario", "single", "--bind", "tcp://127.0.0.1:0", "--json"],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
    )
    proc = None
    try:
        assert world.stdout is not None
        serving = json.loads(world.stdout.readline())
        endpoint = serving["endpoint"]
        sock = short_tmp / "q.sock"
        log = short_tmp / "run.log"
        env = {"NOTIFY_SOCKET": listener.address, "WATCHDOG_USEC": "1000000"}
        proc = start_run(
            sock, "--world", endpoint, "--set", "limits.command_timeout_s=2.0", "--set", "modes.initial_mode=manual",
            env=env, log=log,
        )
        ready = listener.wait_for("READY", 30, "1")
        assert ready["STATUS"] == "qbot1: manual" and ready["MAINPID"] == str(proc.pid)
        listener.wait_for("WATCHDOG", 5, "1")  # from the control loop, every WATCHDOG_USEC/2
        assert status(sock)["ready"] is True
        # Operator commands: limits enforced on drive, mode changes by alias.
        drove = qbotd("drive", "--linear", "0", "--angular", "10", "--duration", "0.6", "--json", "--socket", str(sock))
        assert drove.returncode == 0, drove.stderr
        reply = json.loads(drove.stdout)
        assert reply["limited"] is True and reply["angular_radps"] == pytest.approx(3.14159, abs=1e-3)
        assert reply["commands_sent"] >= 3
        assert qbotd("mode", "stop", "--socket", str(sock)).returncode == 0
        wait_status(sock, lambda s: s["mode"] == "stopped" and s["mode_cause"] == "operator", 5)
        assert qbotd("mode", "manual", "--socket", str(sock)).returncode == 0
        wait_status(sock, lambda s: s["mode"] == "manual", 5)
        drive = subprocess.Popen(
            [PYTHON, "-m", "qbotd", "drive", "--linear", "0", "--angular", "1.0", "--duration", "30", "--socket", str(sock)],
            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        try:
            moving = wait_status(sock, lambda s: abs(s["command"]["angular_radps"]) > 0.5, 10)
            assert moving["mode"] == "manual"
            deadline = time.monotonic() + 5.0  # the wheels ramp up at the acceleration limit
            wheels = asyncio.run(world_state(endpoint))
            while abs(wheels[1][0]) <= 0.05 and time.monotonic() < deadline:
                time.sleep(0.05)
                wheels = asyncio.run(world_state(endpoint))
            assert abs(wheels[1][0]) > 0.05, wheels  # the left wheel is turning
            proc.send_signal(signal.SIGTERM)
            t0 = time.monotonic()
            assert proc.wait(10) == 0
            exit_s = time.monotonic() - t0
            wheels = asyncio.run(world_state(endpoint))
        finally:
            drive.kill()
            drive.wait(5)
        assert exit_s < 2.0, f"took {exit_s:.2f} s to exit"
        listener.wait_for("STOPPING", 2, "1")
        lines = [json.loads(line) for line in log.read_text().splitlines() if line.startswith("{")]
        final = [line for line in lines if line.get("event") == "daemon stopped"]
        assert final and final[-1]["final_command"] == [0.0, 0.0]
        assert not sock.exists()
        assert wheels[0] == pytest.approx((0.0, 0.0), abs=1e-6)  # command
        assert wheels[1] == pytest.approx((0.0, 0.0), abs=1e-6)  # achieved rim speeds (no ramp on stop)
    finally:
        if proc is not None:
            stop_process(proc)
        world.send_signal(signal.SIGTERM)
        world.wait(10)
        listener.close()


async def world_state(endpoint: str) -> tuple[tuple[float, float], tuple[float, float]]:
    from qbotd.worldio.client import WorldClient

    client = WorldClient(endpoint)
    client.connect()
    try:
        state = await client.state("qbot1")
    finally:
        client.close()
    return state.command_mps, state.wheels_mps


@pytest.mark.slow
def test_demo_scenario_reaches_follow_and_clients_work(short_tmp: Path) -> None:
    """``qbotd run --driver fake`` on the default demo: ``qbotd status --json`` says follow in 30 s."""
    sock = short_tmp / "q.sock"
    proc = start_run(sock, "--driver", "fake", log=short_tmp / "run.log")
    try:
        t0 = time.monotonic()
        st = wait_status(sock, lambda s: s["mode"] == "follow", 30)
        assert time.monotonic() - t0 < 30
        for key in ("robot_id", "mode", "mode_since_s", "pose", "target", "loop", "battery", "safety", "peers", "dropped_frames"):
            assert key in st
        assert st["robot_id"] == "qbot1" and st["peers"] == [] and st["version"] == __version__
        first = json.loads((short_tmp / "run.log").read_text().splitlines()[0])  # JSON: stdout is a file
        assert first["event"] == "qbotd starting" and first["version"] == __version__
        assert first["config"] == str(REPO / "config" / "robot.toml") or Path("/etc/qbotd/robot.toml").exists()
        assert set(st["pose"]) == {"x_m", "y_m", "theta_rad"}
        assert st["target"]["detected"] in (True, False)
        assert st["loop"]["rate_hz"] == 50.0 and st["loop"]["ticks"] > 0
        second = qbotd("run", "--socket", str(sock), timeout=30)
        assert second.returncode == 2 and "already serving" in second.stderr
        text = qbotd("status", "--socket", str(sock))
        # (The circling ball may have run into the robot by now: then it is "stopped (safety: …)".)
        assert text.returncode == 0 and text.stdout.startswith("qbot1  mode ")
        assert "  loop:    " in text.stdout and "  safety:  " in text.stdout and "  peers:   0" in text.stdout
        # Operator commands through the real CLI (driving itself: the shared-world test, where
        # no circling ball can bump the robot mid-test).
        bad = qbotd("drive", "--linear", "0.1", "--socket", str(sock))
        assert bad.returncode == 1 and "not in manual mode" in bad.stderr
        unknown = qbotd("mode", "dance", "--socket", str(sock))
        assert unknown.returncode == 1 and "unknown mode 'dance'" in unknown.stderr
        proc.send_signal(signal.SIGINT)
        assert proc.wait(10) == 0
    finally:
        stop_process(proc)


def test_client_without_daemon_is_one_line_exit_1(short_tmp: Path) -> None:
    for args in (["status"], ["mode", "detect"], ["drive", "--linear", "0.1"]):
        out = qbotd(*args, "--socket", str(short_tmp / "none.sock"))
        assert out.returncode == 1
        assert out.stderr.count("\n") == 1 and "no qbotd daemon is running" in out.stderr
        assert "Traceback" not in out.stderr


def test_run_rejects_bad_config_in_one_line(short_tmp: Path) -> None:
    out = qbotd("run", "--socket", str(short_tmp / "x.sock"), "--set", "control.rate_hz=-5")
    assert out.returncode == 2 and "control.rate_hz" in out.stderr and "Traceback" not in out.stderr
    out = qbotd("run", "--socket", str(short_tmp / "x.sock"), "--driver", "warp")
    assert out.returncode == 2 and "unknown driver 'warp'" in out.stderr
    out = qbotd("drive", "--linear", "nan", "--socket", str(short_tmp / "x.sock"))
    assert out.returncode == 2 and "finite" in out.stderr


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@pytest.mark.slow
def test_fleet_extension_and_recording_through_qbotd_run(short_tmp: Path) -> None:
    """Two ``qbotd run --fleet`` daemons in one world see each other (the component API end to
    end), and ``--record`` writes the daemon's telemetry to MCAP."""
    from mcap.reader import make_reader

    fleet = short_tmp / "fleet.toml"
    robots = "".join(
        f'[[robots]]\nid = "{rid}"\npub = "tcp://127.0.0.1:{free_port()}"\nrouter = "tcp://127.0.0.1:{free_port()}"\n'
        for rid in ("qbot1", "qbot2")
    )
    fleet.write_text(f'[mesh]\nsecurity = "plain"\n\n{robots}')
    world = subprocess.Popen(
        [PYTHON, "-m", "qbotd", "world", "--scenario", "demo", "--bind", "tcp://127.0.0.1:0", "--json"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
    )
    procs: list[subprocess.Popen[bytes]] = []
    try:
        assert world.stdout is not None
        endpoint = json.loads(world.stdout.readline())["endpoint"]
        record = short_tmp / "rec"
        record.mkdir()
        for rid in ("qbot1", "qbot2"):
            extra = ["--record", str(record)] if rid == "qbot1" else []
            procs.append(start_run(
                short_tmp / f"{rid}.sock", "--robot-id", rid, "--world", endpoint, "--fleet", str(fleet), *extra,
                log=short_tmp / f"{rid}.log",
            ))
        st = wait_status(
            short_tmp / "qbot1.sock",
            lambda s: any(p.get("id") == "qbot2" for p in s["peers"]) and s["mode"] != "startup",
            30,
        )
        assert "encircle" in st["modes"] and "formation" in st["modes"]
        fleet_reply = subprocess.run(
            [PYTHON, "-c", f"import json; from qbotd.daemon.control_socket import request; print(json.dumps(request(__import__('pathlib').Path('{short_tmp / 'qbot1.sock'}'), {{'cmd': 'fleet'}})))"],
            capture_output=True, text=True, cwd=REPO, timeout=20,
        )
        assert json.loads(fleet_reply.stdout)["ok"] is True
        for proc in procs:
            proc.send_signal(signal.SIGTERM)
        assert [proc.wait(10) for proc in procs] == [0, 0]
    finally:
        for proc in procs:
            stop_process(proc)
        world.send_signal(signal.SIGTERM)
        world.wait(10)
    files = list(record.glob("qbot1-*.mcap"))
    assert len(files) == 1
    with files[0].open("rb") as fh:
        topics = {channel.topic for _, channel, _ in make_reader(fh).iter_messages()}
    assert {"/qbot1/mode", "/qbot1/wheel_cmd", "/qbot1/pose", "/qbot1/target"} <= topics


@pytest.mark.slow
def test_bench_loop_reports_every_target_metric() -> None:
    out = qbotd("bench", "loop", "--duration", "1.5", "--starts", "1", "--json", timeout=60)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    for key in ("latency_ms_p99", "jitter_ms_p99", "rss_mb", "ready_s_median", "sigterm_exit_s_max"):
        assert isinstance(result[key], float) and result[key] > 0, key
    assert result["latency_samples"] > 10 and result["periodic_ticks"] > 40
    assert 20 < result["rss_mb"] < 1000
    bad = qbotd("bench", "loop", "--duration", "0")
    assert bad.returncode == 2 and "--duration must be > 0" in bad.stderr


_CAPTURE_DRIVER_CONFIG = """
import json, sys
import qbotd.drivers.registry as registry
from qbotd.cli import main

def capture(config, eps=None):
    pose = config.start_pose
    print("START_POSE " + json.dumps([pose.x_m, pose.y_m, pose.theta_deg]), flush=True)
    raise registry.DriverRegistryError("driver not needed: the config was captured")

registry.create_driver = capture
sys.exit(main(sys.argv[1:]))
"""


def _run_capturing_driver_config(short_tmp: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [PYTHON, "-c", _CAPTURE_DRIVER_CONFIG, "run", "--driver", "qbot2", "--camera", "none",
         "--socket", str(short_tmp / "q.sock"), "--fleet", str(REPO / "config" / "fleet.toml"), *args],
        capture_output=True, text=True, timeout=60, cwd=REPO,
    )


def test_with_fleet_the_driver_starts_at_the_fleet_files_start_pose(short_tmp: Path) -> None:
    # README/docs/fleet.md: each real robot starts at its [[robots]] start_pose in fleet.toml.  It
    # used to be parsed and never used: three QBot2s with a plain robot.toml all believed they
    # started at (0, 0) in the shared frame.
    result = _run_capturing_driver_config(short_tmp, "--robot-id", "qbot2")
    assert "START_POSE [1.5, 0.5, 180.0]" in result.stdout, result.stdout + result.stderr
    # robot.toml's own start pose is used when the fleet entry has none ...
    fleet = short_tmp / "fleet.toml"
    fleet.write_text('[mesh]\nsecurity = "plain"\n[[robots]]\nid = "qbot1"\npub = "tcp://127.0.0.1:5991"\nrouter = "tcp://127.0.0.1:5992"\n')
    result = _run_capturing_driver_config(short_tmp, "--fleet", str(fleet), "--set", "start_pose.x_m=2.0")
    assert "START_POSE [2.0, 0.0, 0.0]" in result.stdout, result.stdout + result.stderr
    # ... and two different start poses are refused before anything starts: exit 2, one line.
    result = _run_capturing_driver_config(short_tmp, "--robot-id", "qbot2", "--set", "start_pose.x_m=2.0")
    assert result.returncode == 2 and "START_POSE" not in result.stdout
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "robots[1].start_pose" in lines[0] and "give it in one place" in lines[0], result.stderr
