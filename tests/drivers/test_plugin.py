"""A driver from another package: pip-installed with its entry point, configured by its own
``[toy]`` table, run by ``qbotd run``, and checked by the shipped conformance check.

The package (tests/data/qbotd-toy-driver) is installed for real with pip into a target directory
that the subprocesses put on their path, so the suite's environment is left as it was.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from qbotd.daemon.control_socket import DaemonNotRunning, request
from qbotd.testing.checkout import REPO

PACKAGE = REPO / "tests" / "data" / "qbotd-toy-driver"


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The toy driver, pip-installed (no network: no build isolation, no dependencies)."""
    target = tmp_path_factory.mktemp("toy-site")
    build = tmp_path_factory.mktemp("toy-build")
    subprocess.run(["cp", "-r", str(PACKAGE), str(build / "src")], check=True)  # pip builds in place
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation", "--no-index",
         "--target", str(target), str(build / "src")],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert list(target.glob("qbotd_toy_driver-*.dist-info/entry_points.txt"))
    return target


def _env(site: Path) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(site)}


def _config(tmp_path: Path, toy: str = "speed_scale = 0.5\nlabel = \"worn\"\n") -> Path:
    path = tmp_path / "robot.toml"
    path.write_text(f'[robot]\nid = "toy1"\ndriver = "toy"\n[camera]\nkind = "none"\n[toy]\n{toy}')
    return path


def _qbotd(site: Path, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "qbotd", *args], capture_output=True, text=True,
                          timeout=timeout, env=_env(site), cwd=REPO)


def test_the_installed_driver_is_found_and_validates_its_own_table(site: Path, tmp_path: Path) -> None:
    ok = _qbotd(site, "config", "show", "--config", str(_config(tmp_path)))
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["robot"]["toy"] == {"label": "worn", "speed_scale": 0.5, "battery_percent": 90.0}
    bad = _qbotd(site, "config", "check", "--config", str(_config(tmp_path, "speed_scale = 7.0\n")))
    assert bad.returncode == 2
    assert f"{tmp_path / 'robot.toml'}: toy.speed_scale: expected a float <= 1.0, got 7.0" in bad.stderr
    typo = _qbotd(site, "config", "check", "--config", str(_config(tmp_path, "sped_scale = 0.5\n")))
    assert typo.returncode == 2 and "toy.sped_scale: unknown key" in typo.stderr
    # Without the package installed the same table is an unknown key of robot.toml itself.
    plain = subprocess.run([sys.executable, "-m", "qbotd", "config", "check", "--config", str(_config(tmp_path))],
                           capture_output=True, text=True, timeout=60, cwd=REPO)
    assert plain.returncode == 2 and "toy: unknown key" in plain.stderr


def test_the_installed_driver_passes_the_conformance_check(site: Path, tmp_path: Path) -> None:
    code = textwrap.dedent(f"""
        import asyncio, json
        from qbotd.config.robot import load_robot_config
        from qbotd.drivers.registry import create_driver
        from qbotd.testing.conformance import check_driver

        driver = create_driver(load_robot_config({str(_config(tmp_path))!r}))
        report = asyncio.run(check_driver(driver))
        print(json.dumps({{"driver": report.driver, "checks": report.checks, "camera": report.camera}}))
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=_env(site))
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report["driver"] == "toy" and report["camera"] is False
    assert "driver.close(): idempotent" in report["checks"] and len(report["checks"]) >= 10


def _request(path: Path, cmd: str, **fields: Any) -> dict[str, Any]:
    return request(path, {"cmd": cmd, **fields}, timeout_s=5.0)


@pytest.fixture
def toy_daemon(site: Path, tmp_path: Path) -> Iterator[tuple[subprocess.Popen[str], Path]]:
    sock = tmp_path / "toy1.sock"
    proc = subprocess.Popen(
        [sys.executable, "-m", "qbotd", "run", "--config", str(_config(tmp_path)), "--socket", str(sock)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=_env(site), cwd=REPO,
    )
    try:
        yield proc, sock
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _wait(sock: Path, proc: subprocess.Popen[str], what: Any, timeout_s: float = 20.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    last: dict[str, Any] = {}
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stdout.read() if proc.stdout else ""
        try:
            last = _request(sock, "status")["result"]
            if what(last):
                return last
        except (DaemonNotRunning, OSError, ValueError, KeyError):
            pass
        time.sleep(0.05)
    raise AssertionError(f"not reached: {last}")


def test_qbotd_run_drives_the_installed_driver(toy_daemon: tuple[subprocess.Popen[str], Path]) -> None:
    proc, sock = toy_daemon
    status = _wait(sock, proc, lambda s: s["ready"])
    assert status["driver"] == "toy" and status["base"]["label"] == "worn" and status["camera"]["kind"] == "none"
    assert _request(sock, "mode", mode="manual")["ok"]
    _wait(sock, proc, lambda s: s["mode"] == "manual")
    end = time.monotonic() + 1.0
    while time.monotonic() < end:  # the manual dead-man wants a fresh command every 0.5 s
        assert _request(sock, "drive", linear_mps=0.2, angular_radps=0.0)["ok"]
        time.sleep(0.1)
    moved = _wait(sock, proc, lambda s: s["pose"]["x_m"] > 0.05)
    # the worn gearbox: odometry reports half the commanded speed
    assert moved["pose"]["x_m"] < 0.2 * 1.2 * 0.5 + 0.05
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=10) == 0
