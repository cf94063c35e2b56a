"""A calibration that cannot be saved never crashes the daemon; the save never follows a link.

Before: a full disk or a directory at the temp path raised ``ConfigError`` out of the vision task
(the daemon crashed, and recalibration recurs by itself after 60 s without a target: a crash
loop); the temp name was predictable (``<name>.tmp``) and a planted symlink there was followed.
"""

from __future__ import annotations

import contextlib
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from qbotd.core.errors import ConfigError
from qbotd.perception.calibration import ColorCalibration, load_calibration, save_calibration
from qbotd.testing.daemon import robot_config, start_daemon, write_scenario

VISIBLE = """
    name = "visible"
    [room]
    min_x_m = -3.0
    min_y_m = -3.0
    max_x_m = 3.0
    max_y_m = 3.0
    [[robots]]
    name = "qbot1"
    x_m = 0.0
    y_m = 0.0
    theta_deg = 0.0
    [target]
    color = [235, 205, 30]
    motion = { kind = "static", x_m = 1.5, y_m = 0.0 }
"""


def _calibration() -> ColorCalibration:
    return ColorCalibration(hsv_lower=(20, 100, 80), hsv_upper=(35, 255, 255), source="test")


def test_a_planted_symlink_is_not_followed(tmp_path: Path) -> None:
    victim = tmp_path / "victim"
    victim.write_text("precious\n")
    target = tmp_path / "cal.toml"
    for name in ("cal.toml.tmp", ".cal.toml.tmp", "cal.toml~"):
        (tmp_path / name).symlink_to(victim)
    save_calibration(_calibration(), target)
    assert victim.read_text() == "precious\n"
    assert load_calibration(target).source == "test"
    assert not target.is_symlink()
    leftovers = {p.name for p in tmp_path.iterdir()} - {"victim", "cal.toml", "cal.toml.tmp", ".cal.toml.tmp", "cal.toml~"}
    assert leftovers == set()


def test_a_symlink_at_the_target_is_replaced_not_followed(tmp_path: Path) -> None:
    victim = tmp_path / "victim"
    victim.write_text("precious\n")
    target = tmp_path / "cal.toml"
    target.symlink_to(victim)
    save_calibration(_calibration(), target)
    assert victim.read_text() == "precious\n" and not target.is_symlink()


@pytest.fixture
def full_disk(tmp_path: Path) -> Iterator[Path]:
    """A real, full filesystem (a 64 KiB tmpfs filled up); skipped where mounting is not allowed."""
    mnt = tmp_path / "full"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        with contextlib.suppress(OSError), (mnt / "filler").open("wb") as fh:
            while True:
                fh.write(b"\0" * 4096)
                fh.flush()
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_a_full_disk_is_a_clear_error_and_leaves_the_old_file(full_disk: Path) -> None:
    target = full_disk / "cal.toml"
    with pytest.raises(ConfigError, match="cannot write calibration"):
        save_calibration(_calibration(), target)
    assert not target.exists()
    assert sorted(p.name for p in full_disk.iterdir()) == ["filler"]


@pytest.mark.looptime
async def test_a_calibration_that_cannot_be_saved_does_not_crash_the_daemon(tmp_path: Path) -> None:
    from qbotd.daemon.app import DaemonOptions

    blocker = tmp_path / "not-a-dir"
    blocker.write_text("")
    config = robot_config(write_scenario(tmp_path, VISIBLE), ("modes.initial_mode", "stopped"))
    h = await start_daemon(
        config, options=DaemonOptions(vision_inline=True, serve_socket=False, calibration_out=blocker / "cal.toml")
    )
    await h.wait_mode("stopped", 10)
    h.daemon.request_mode("recalibrate")
    await h.wait_mode("recalibration", 2)
    await h.wait_mode("stopped", 10)
    assert not h.task.done()
    status = h.daemon.status()
    assert status["calibration"]["save_errors"] == 1
    assert "cannot write calibration" in status["calibration"]["last_save_error"]
    assert h.daemon.mode == "stopped" and h.daemon.crash is None
    await h.stop()
