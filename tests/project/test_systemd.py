"""The shipped systemd unit, udev rule and sysusers snippet."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from qbotd.testing.checkout import REPO

SYSTEMD = REPO / "systemd"
UNIT = SYSTEMD / "qbotd@.service"
QBOTD = REPO / ".venv" / "bin" / "qbotd"


def unit_settings() -> dict[str, list[str]]:
    settings: dict[str, list[str]] = {}
    for line in UNIT.read_text().splitlines():
        if line and not line.startswith(("#", "[")) and "=" in line:
            key, value = line.split("=", 1)
            settings.setdefault(key, []).append(value)
    return settings


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_systemd_analyze_verify_passes(tmp_path: Path) -> None:
    if not QBOTD.exists():
        pytest.skip(f"{QBOTD} missing: verify needs an executable ExecStart")
    # The installed unit runs /opt/qbotd/.venv/bin/qbotd; verify needs the binary to exist.
    text = UNIT.read_text().replace("/opt/qbotd/.venv/bin/qbotd", str(QBOTD))
    instance = tmp_path / "qbotd@qbot1.service"
    (tmp_path / "qbotd@.service").write_text(text)
    instance.write_text(text)
    out = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", str(instance)], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    problems = [line for line in out.stderr.splitlines() if "qbotd@" in line]
    assert problems == []


def test_unit_is_a_hardened_notify_service() -> None:
    s = unit_settings()
    assert s["Type"] == ["notify"]
    assert s["Restart"] == ["on-failure"]
    assert s["WatchdogSec"] and float(s["WatchdogSec"][0]) > 0
    assert s["NoNewPrivileges"] == ["yes"] and s["ProtectSystem"] == ["strict"]
    assert s["ProtectHome"] == ["yes"] and s["PrivateTmp"] == ["yes"]
    assert s["RuntimeDirectory"] == ["qbotd"]
    assert s["SupplementaryGroups"] == ["dialout plugdev"]
    assert {"char-ttyUSB rw", "/dev/kobuki rw", "char-usb_device rw"} <= set(s["DeviceAllow"])
    assert s["StandardOutput"] == ["journal"]
    assert "--robot-id %i" in s["ExecStart"][0]
    assert "QBOTD_RUNTIME_DIR=%t/qbotd" in s["Environment"]


def test_udev_rule_names_the_kobuki_with_low_latency() -> None:
    rules = [line for line in (SYSTEMD / "60-kobuki.rules").read_text().splitlines() if line and not line.startswith("#")]
    pair = re.compile(r'^\s*([A-Za-z_]+(?:\{[^}]+\})?)\s*(==|!=|\+=|:=|=)\s*"([^"]*)"\s*$')
    for rule in rules:
        for part in rule.split(","):
            assert pair.match(part), f"not a udev key/op/value: {part!r} in {rule!r}"
    tty = next(r for r in rules if 'SYMLINK+="kobuki"' in r)
    assert 'ATTRS{idVendor}=="0403"' in tty and 'ATTRS{idProduct}=="6001"' in tty and 'GROUP="dialout"' in tty
    assert any('ATTR{latency_timer}="1"' in r and "ftdi_sio" in r for r in rules)


def test_sysusers_snippet_adds_the_groups() -> None:
    lines = [l.split() for l in (SYSTEMD / "qbotd.sysusers.conf").read_text().splitlines() if l and not l.startswith("#")]
    assert ["m", "qbotd", "dialout"] in lines and ["m", "qbotd", "plugdev"] in lines
    assert any(l[:2] == ["u", "qbotd"] for l in lines)
