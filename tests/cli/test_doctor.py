"""``qbotd doctor`` against real files, a real pty Kobuki, real permissions and a real peer daemon."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from qbotd.mesh import keys
from qbotd.mesh.standalone import free_ports
from qbotd.worldio.kobuki_pty import SimulatedKobuki

from qbotd.testing.checkout import REPO


@pytest.fixture
def kobuki() -> Iterator[SimulatedKobuki]:
    sim = SimulatedKobuki()
    sim.start()
    yield sim
    sim.stop()


def doctor(tmp: Path, *args: str) -> tuple[int, dict[str, Any], dict[str, dict[str, Any]]]:
    result = subprocess.run(
        [sys.executable, "-m", "qbotd", "doctor", "--json", "--systemd-dir", str(tmp / "systemd"), "--udev-dir", str(tmp / "udev"),
         "--sysfs-usb", str(tmp / "usb"), "--record-dir", str(tmp), *args],
        capture_output=True, text=True, cwd=REPO, timeout=60,
    )
    assert "Traceback" not in result.stderr, result.stderr
    report = json.loads(result.stdout)
    return result.returncode, report, {c["name"]: c for c in report["checks"]}


def robot_toml(tmp: Path, device: str, robot_id: str = "qbot1", camera: str = "none") -> Path:
    path = tmp / f"{robot_id}.toml"
    path.write_text(f'[robot]\nid = "{robot_id}"\ndriver = "qbot2"\n[camera]\nkind = "{camera}"\n[qbot2]\ndevice = "{device}"\n')
    return path


def test_a_ready_robot_passes_and_the_table_says_so(tmp_path: Path, kobuki: SimulatedKobuki) -> None:
    (tmp_path / "systemd").mkdir()
    (tmp_path / "systemd" / "qbotd@.service").write_text("[Unit]\n")
    (tmp_path / "udev").mkdir()
    (tmp_path / "udev" / "60-kobuki.rules").write_text("")
    cfg = robot_toml(tmp_path, kobuki.device)
    user = os.environ.get("USER") or "root"
    code, report, checks = doctor(tmp_path, "--config", str(cfg), "--service-user", "root" if os.getuid() == 0 else user)
    assert code == 0, report
    assert report["ready"] is True
    assert checks["serial device"]["status"] == "ok"
    assert checks["kobuki firmware"]["status"] == "ok" and "firmware 1.2.0" in checks["kobuki firmware"]["detail"]
    assert checks["systemd"]["status"] == "ok" and checks["disk"]["status"] == "ok"
    text = subprocess.run([sys.executable, "-m", "qbotd", "doctor", "--config", str(cfg), "--systemd-dir", str(tmp_path / "systemd"),
                           "--udev-dir", str(tmp_path / "udev")], capture_output=True, text=True, cwd=REPO, timeout=60)
    assert text.returncode == 0 and text.stdout.splitlines()[-1] == "ready to run"


def test_a_serial_port_the_service_user_cannot_open_fails_with_the_fix(tmp_path: Path, kobuki: SimulatedKobuki) -> None:
    os.chmod(kobuki.device, 0o600)  # like a tty without the udev rule: owner only
    code, report, checks = doctor(tmp_path, "--config", str(robot_toml(tmp_path, kobuki.device)), "--service-user", "nobody")
    assert code == 1 and report["ready"] is False
    serial = checks["serial device"]
    assert serial["status"] == "fail" and "not readable and writable by nobody" in serial["detail"]
    assert "usermod -aG" in serial["fix"] and "60-kobuki.rules" in serial["fix"]
    assert checks["systemd"]["status"] == "warn" and checks["systemd"]["required"] is False


def test_missing_device_bad_config_no_kinect_and_a_full_disk_each_fail(tmp_path: Path) -> None:
    code, _, checks = doctor(tmp_path, "--config", str(robot_toml(tmp_path, str(tmp_path / "ttyUSB9"))))
    assert code == 1
    assert checks["serial device"]["status"] == "fail" and "not present" in checks["serial device"]["detail"]
    assert checks["kobuki firmware"]["status"] == "fail"
    bad = tmp_path / "bad.toml"
    bad.write_text("[control]\nk_v = -1\n")
    code, _, checks = doctor(tmp_path, "--config", str(bad))
    assert code == 1 and checks["config"]["detail"] == f"{bad}: control.k_v: expected a float >= 0.0, got -1"
    kinect_cfg = tmp_path / "kinect.toml"
    kinect_cfg.write_text('[camera]\nkind = "kinect"\n')
    code, _, checks = doctor(tmp_path, "--config", str(kinect_cfg))
    assert code == 1 and checks["kinect"]["status"] == "fail" and "045e:02ae" in checks["kinect"]["detail"]
    usb = tmp_path / "usb" / "1-1.4"
    usb.mkdir(parents=True)
    (usb / "idVendor").write_text("045e\n")
    (usb / "idProduct").write_text("02ae\n")
    code, _, checks = doctor(tmp_path, "--config", str(kinect_cfg))
    assert checks["kinect"]["status"] in ("ok", "fail") and "1-1.4" in checks["kinect"]["detail"]
    code, _, checks = doctor(tmp_path, "--config", str(robot_toml(tmp_path, "/dev/null").with_name("qbot1.toml")), "--min-free-gb", "1e9")
    assert checks["disk"]["status"] == "fail" and "free space" in checks["disk"]["fix"]


def test_fleet_keys_and_the_clock_against_a_running_peer(tmp_path: Path, kobuki: SimulatedKobuki) -> None:
    ports = free_ports(4)
    fleet = tmp_path / "fleet.toml"
    fleet.write_text(
        '[mesh]\nkeys_dir = "keys"\n'
        f'[[robots]]\nid = "qbot1"\npub = "tcp://127.0.0.1:{ports[0]}"\nrouter = "tcp://127.0.0.1:{ports[1]}"\n'
        f'[[robots]]\nid = "qbot2"\npub = "tcp://127.0.0.1:{ports[2]}"\nrouter = "tcp://127.0.0.1:{ports[3]}"\n'
    )
    keys.generate(tmp_path / "keys", ["qbot1", "qbot2"], force=True)
    secret = tmp_path / "keys" / "qbot1.key_secret"
    os.chmod(secret, 0o644)
    cfg = robot_toml(tmp_path, "/dev/null")
    _, _, checks = doctor(tmp_path, "--config", str(cfg), "--fleet", str(fleet), "--timeout", "0.5")
    assert checks["keys"]["status"] == "fail" and checks["keys"]["fix"] == f"chmod 600 {secret}"
    os.chmod(secret, 0o600)
    # qbot2 is a real daemon on the pty Kobuki; its states are stamped on the wall clock (hardware)
    peer_cfg = robot_toml(tmp_path, kobuki.device, robot_id="qbot2")
    log = (tmp_path / "peer.log").open("w")
    peer = subprocess.Popen(
        [sys.executable, "-m", "qbotd", "run", "--config", str(peer_cfg), "--fleet", str(fleet), "--socket", str(tmp_path / "q2.sock")],
        stdout=log, stderr=subprocess.STDOUT, cwd=REPO,
    )
    try:
        deadline = time.monotonic() + 20.0
        while not (tmp_path / "q2.sock").exists():
            assert peer.poll() is None and time.monotonic() < deadline, (tmp_path / "peer.log").read_text()
            time.sleep(0.1)
        _, _, checks = doctor(tmp_path, "--config", str(cfg), "--fleet", str(fleet), "--timeout", "5")
        assert checks["keys"]["status"] == "ok"
        clock = checks["clock"]
        assert clock["status"] == "ok", clock
        offset_ms = float(clock["detail"].split("qbot2 ")[1].split(" ms")[0])
        assert abs(offset_ms) < 50.0
    finally:
        peer.terminate()
        peer.wait(10)
        log.close()
