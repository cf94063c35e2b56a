"""The daemon in-process on a FakeDriver and a scenario world, on a fast-forwarded loop clock."""

from __future__ import annotations

import asyncio
import math
import re
from pathlib import Path
from typing import Any

import pytest

from qbotd.core.geometry import Pose2D
from qbotd.daemon.app import DaemonCrashed
from qbotd.daemon.control_socket import RequestError
from qbotd.testing.checkout import REPO
from qbotd.testing.daemon import HIDDEN_BALL, WALL_AHEAD, robot_config, start_daemon, write_scenario

SINGLE = REPO / "config" / "scenarios" / "single.toml"

ROOM = """
    [room]
    min_x_m = -3.0
    min_y_m = -3.0
    max_x_m = 3.0
    max_y_m = 3.0
"""


@pytest.mark.looptime
async def test_target_behind_is_found_and_followed_to_standoff() -> None:
    """single.toml: the ball is 2 m behind.  Stated time: at the stand-off within 25 s."""
    h = await start_daemon(robot_config(SINGLE))
    await h.wait_mode("detection", 10)
    took = await h.wait_mode("follow", 15)
    assert h.daemon.machine is not None and h.daemon.machine.cause.startswith("event: target seen")
    assert took < 15
    standoff = h.daemon.config.control.standoff_m

    def at_standoff() -> bool:
        t = h.daemon.latest.perception.target if h.daemon.latest else None
        return bool(t and t.detected and abs(t.range_m - standoff) < 0.1)

    await h.wait_for(at_standoff, 25)
    await asyncio.sleep(2.0)  # it holds there
    assert h.daemon.mode == "follow"
    target = h.daemon.latest.perception.target  # type: ignore[union-attr]
    assert abs(target.range_m - standoff) < 0.1
    assert abs(target.bearing_rad) < math.radians(5)
    # Ground truth: camera-to-centre range 0.8 m ↔ axle-to-centre ≈ 0.1 + √(0.8² − 0.18²) ≈ 0.88 m.
    assert h.distance_to_target_m() == pytest.approx(0.88, abs=0.1)
    status = h.daemon.status()
    assert status["mode"] == "follow" and status["target"]["detected"]
    assert status["loop"]["ticks"] > 0 and status["camera"]["frames"] > 0
    await h.stop()


@pytest.mark.looptime
async def test_target_hidden_for_more_than_target_lost_returns_to_detection() -> None:
    h = await start_daemon(robot_config(SINGLE))
    await h.wait_mode("follow", 25)
    await asyncio.sleep(1.0)
    # Turn the robot's back to the ball (teleport in the world): it no longer sees it.
    pose = h.world.pose(h.name)
    h.world.place(h.name, Pose2D(pose.x_m, pose.y_m, pose.theta_rad + math.pi))
    lost_at = asyncio.get_running_loop().time()
    await h.wait_mode("detection", 10)
    waited = asyncio.get_running_loop().time() - lost_at
    lost_s = h.daemon.config.modes.target_lost_s
    assert lost_s <= waited < lost_s + 1.0
    assert h.daemon.machine is not None and "target not seen" in h.daemon.machine.cause
    # ... and detection finds it again (it was last seen behind: it turns back that way).
    await h.wait_mode("follow", 15)
    await h.stop()


@pytest.mark.slow
@pytest.mark.looptime
async def test_nothing_found_for_detection_timeout_goes_to_recalibration_and_back(tmp_path: Path) -> None:
    cal_out = tmp_path / "cal.toml"
    from qbotd.daemon.app import DaemonOptions

    h = await start_daemon(
        robot_config(write_scenario(tmp_path, HIDDEN_BALL)),
        options=DaemonOptions(vision_inline=True, serve_socket=False, calibration_out=cal_out),
    )
    await h.wait_mode("detection", 10)
    took = await h.wait_mode("recalibration", 70)
    assert took == pytest.approx(h.daemon.config.modes.detection_timeout_s, abs=1.0)
    assert h.daemon.machine is not None and h.daemon.machine.cause == "timeout: no target found"
    # Recalibration is stationary: stopped once the base has braked the search's turn (at its
    # angular deceleration limit) and a control tick or two has passed.
    cfg = h.daemon.config
    await asyncio.sleep(cfg.control.search_rate_radps / cfg.limits.max_angular_accel_radps2 + 0.2)
    assert h.wheel_speeds() == pytest.approx((0.0, 0.0), abs=1e-3)
    await h.wait_mode("detection", 25)
    assert "recalibration" in h.daemon.machine.cause
    assert h.daemon.counters.recalibrations == 1
    await h.stop()


@pytest.mark.looptime
async def test_bumper_hit_stops_at_once_and_moves_to_stopped(tmp_path: Path) -> None:
    h = await start_daemon(robot_config(write_scenario(tmp_path, WALL_AHEAD), ("modes.initial_mode", "manual")))
    await h.wait_mode("manual", 10)

    def drive() -> None:
        h.daemon.socket_commands["drive"]({"linear_mps": 0.3, "angular_radps": 0.0})

    drive()
    # Keep the command alive like `qbotd drive --duration` does, until the bumper stops it all.
    while h.daemon.mode == "manual":
        drive()
        await asyncio.sleep(0.1)
        assert asyncio.get_running_loop().time() < 60
    assert h.daemon.mode == "stopped"
    assert h.daemon.machine is not None and h.daemon.machine.cause.startswith("safety: bumper")
    assert h.daemon.counters.safety_events >= 1
    assert h.wheel_speeds() == pytest.approx((0.0, 0.0), abs=1e-3)
    with pytest.raises(RequestError, match="safety sensor active"):
        h.daemon.request_mode("follow")
    # The operator may back off in manual mode (reverse only while the bumper is pressed).
    h.daemon.request_mode("manual")
    await h.wait_mode("manual", 2)
    for _ in range(10):
        h.daemon.socket_commands["drive"]({"linear_mps": -0.2, "angular_radps": 0.0})
        await asyncio.sleep(0.1)
    assert not h.daemon.safety.triggered
    await h.stop()


@pytest.mark.looptime
async def test_manual_command_expires_after_half_a_second() -> None:
    h = await start_daemon(robot_config(SINGLE, ("modes.initial_mode", "manual")))
    await h.wait_mode("manual", 10)
    reply = h.daemon.socket_commands["drive"]({"linear_mps": 0.2, "angular_radps": 0.0})
    assert reply["linear_mps"] == pytest.approx(0.2) and reply["expires_s"] == 0.5
    await asyncio.sleep(0.4)
    assert h.daemon.last_command.linear_mps == pytest.approx(0.2)
    assert h.wheel_speeds()[0] > 0.1
    await asyncio.sleep(0.2)  # 0.6 s after the only command
    assert h.daemon.last_command.linear_mps == 0.0
    await asyncio.sleep(0.5)
    assert h.wheel_speeds() == pytest.approx((0.0, 0.0), abs=1e-3)
    with pytest.raises(RequestError, match="finite number"):
        h.daemon.socket_commands["drive"]({"linear_mps": "fast"})
    await h.stop()


@pytest.mark.looptime
async def test_stalled_control_loop_is_stopped_by_the_base_watchdog() -> None:
    h = await start_daemon(robot_config(SINGLE, ("modes.initial_mode", "manual")))
    await h.wait_mode("manual", 10)
    h.daemon.socket_commands["drive"]({"linear_mps": 0.0, "angular_radps": 1.0})
    await asyncio.sleep(0.3)
    assert abs(h.wheel_speeds()[1]) > 0.05
    h.daemon.socket_commands["drive"]({"linear_mps": 0.0, "angular_radps": 1.0})
    h.daemon.inject_control_stall(1.0)  # the loop sends nothing for a second
    await asyncio.sleep(0.5)
    assert h.wheel_speeds() == pytest.approx((0.0, 0.0), abs=1e-3)
    assert any(e.kind == "watchdog" for e in h.world.events)
    await h.stop()


@pytest.mark.looptime
async def test_camera_that_stops_delivering_faults_and_recovers() -> None:
    h = await start_daemon(robot_config(SINGLE))
    await h.wait_mode("detection", 10)
    camera: Any = h.driver.camera
    original = camera.read_frame
    gate = asyncio.Event()

    async def frozen() -> Any:
        await gate.wait()
        return await original()

    camera.read_frame = frozen  # the device stops answering (an unplugged Kinect)
    await h.wait_mode("fault", 5)
    assert h.daemon.camera_stalled
    assert "camera" in h.daemon.status()["fault"]
    await asyncio.sleep(0.5)
    assert h.daemon.last_command.angular_radps == 0.0
    assert h.wheel_speeds() == pytest.approx((0.0, 0.0), abs=1e-3)
    camera.read_frame = original
    gate.set()
    await h.wait_mode("detection", 5)
    assert h.daemon.machine is not None and h.daemon.machine.cause == "event: camera frames resumed"
    await h.stop()


class CrashingComponent:
    """An extension whose task fails after a while (a mesh that hits a bug)."""

    name = "crasher"

    def __init__(self) -> None:
        self.stopped = False

    async def start(self, daemon: Any) -> None:
        self.daemon = daemon

    async def run(self) -> None:
        await asyncio.sleep(3.0)
        raise RuntimeError("component bug")

    async def stop(self) -> None:
        self.stopped = True


@pytest.mark.looptime
async def test_crashed_task_stops_the_robot_and_the_daemon_fails(capsys: pytest.CaptureFixture[str]) -> None:
    comp = CrashingComponent()
    h = await start_daemon(robot_config(SINGLE), components=[comp])
    await h.wait_mode("detection", 10)
    await asyncio.sleep(0.5)
    assert abs(h.wheel_speeds()[0]) > 0.03  # searching: turning in place
    with pytest.raises(DaemonCrashed, match="component bug"):
        await asyncio.wait_for(h.task, 10)
    assert comp.stopped
    assert h.wheel_speeds() == pytest.approx((0.0, 0.0), abs=1e-3)
    assert h.daemon.crash == "RuntimeError: component bug"
    logged = capsys.readouterr().out
    assert "task crashed, stopping the robot" in logged and "Traceback" in logged


@pytest.mark.looptime
async def test_no_camera_offers_only_manual_and_stopped() -> None:
    h = await start_daemon(robot_config(SINGLE, ("camera.kind", "none")))
    await h.wait_mode("stopped", 5)
    assert h.daemon.machine is not None
    assert sorted(n for n, s in h.daemon.machine.specs.items() if s.operator) == ["manual", "stopped"]
    with pytest.raises(RequestError, match="no camera"):
        h.daemon.request_mode("detect")
    assert h.daemon.request_mode("manual") == "manual"
    await h.wait_mode("manual", 2)
    await h.stop()


@pytest.mark.looptime
async def test_low_battery_fails_startup_into_fault(tmp_path: Path) -> None:
    body = Path(SINGLE).read_text() + "\n[battery]\nstart_v = 13.3\n"
    h = await start_daemon(robot_config(write_scenario(tmp_path, body)))
    await h.wait_mode("fault", 10)
    assert h.daemon.machine is not None and h.daemon.machine.fault_reason.startswith("startup: battery")
    assert not h.daemon.ready
    with pytest.raises(RequestError, match="startup failed"):
        h.daemon.request_mode("detect")
    await h.stop()


DIMMING = """
    name = "dimming"
    description = "the ball ahead; at 8 s the light drops to 20 % (thresholds tuned for 100 % fail)"
    {ROOM}    [[robots]]
    name = "qbot1"
    x_m = -1.0
    [target]
    motion = { kind = "static", x_m = 1.0, y_m = 0.0 }
    [[lighting]]
    t_s = 8.0
    level = 0.2
""".replace("    {ROOM}", ROOM)


@pytest.mark.looptime
async def test_light_drop_is_recovered_by_recalibration(tmp_path: Path) -> None:
    """follow → (light drops) → detection → timeout → recalibration → detection → follow.

    The search turns slowly (0.05 rad/s) and times out after 5 s, so the robot still faces the
    ball when recalibration (stationary) starts — it can only learn what it sees.
    """
    from qbotd.daemon.app import DaemonOptions
    from qbotd.perception.calibration import load_calibration

    cal_out = tmp_path / "cal.toml"
    config = robot_config(
        write_scenario(tmp_path, DIMMING),
        ("vision.hsv_lower", [20, 100, 80]),  # tuned for full light: V >= 80 loses the ball at 20 %
        ("control.search_rate_radps", 0.05),
        ("modes.detection_timeout_s", 5.0),
    )
    h = await start_daemon(config, options=DaemonOptions(vision_inline=True, serve_socket=False, calibration_out=cal_out))
    await h.wait_mode("follow", 7)
    modes: list[tuple[str, str]] = []
    h.daemon.on_mode.append(lambda mode, previous, cause: modes.append((mode, cause)))
    await h.wait_mode("detection", 14)  # the light dropped at 8 s: the thresholds no longer match
    await h.wait_mode("recalibration", 8)
    await h.wait_mode("follow", 10)
    assert [m for m, _ in modes] == ["detection", "recalibration", "detection", "follow"]
    assert modes[1][1] == "timeout: no target found"
    assert modes[2][1].startswith("event: recalibrated from")
    assert load_calibration(cal_out).source == "recalibration"
    await asyncio.sleep(1.0)
    assert h.daemon.latest is not None and h.daemon.latest.perception.target.detected
    await h.stop()


@pytest.mark.looptime
async def test_startup_diagnostics_report_why_they_failed(tmp_path: Path) -> None:
    slow = await start_daemon(robot_config(SINGLE, ("camera.rate_hz", 2.0)))
    await slow.wait_mode("fault", 10)
    assert slow.daemon.machine is not None
    # A 2 Hz camera gives 0 or 1 frames in the 0.5 s measuring window: 0 or 2 Hz, both too slow.
    assert re.fullmatch(r"startup: camera frame rate [02]\.0 Hz < 5 Hz", slow.daemon.machine.fault_reason)
    assert slow.daemon.capture is not None and slow.daemon.capture.stalls == 0  # slow is not stalled
    await slow.stop()
    missing = tmp_path / "missing-calibration.toml"
    broken = await start_daemon(robot_config(SINGLE, ("vision.calibration_file", str(missing))))
    await broken.wait_mode("fault", 10)
    assert broken.daemon.machine is not None
    assert "calibration/vision setup failed" in broken.daemon.machine.fault_reason
    assert str(missing) in broken.daemon.machine.fault_reason
    assert broken.daemon.status()["fault"].startswith("startup:")
    await broken.stop()


@pytest.mark.looptime
async def test_a_truncated_detector_model_stops_startup_with_one_line(tmp_path: Path) -> None:
    from qbotd.perception.modelfile import shipped_model_path

    blob = shipped_model_path().read_bytes()
    bad = tmp_path / "model.qbm"
    bad.write_bytes(blob[: len(blob) // 3])
    h = await start_daemon(robot_config(SINGLE, ("vision.method", "learned"), ("vision.model_file", str(bad))))
    await h.wait_mode("fault", 10)
    assert h.daemon.machine is not None
    reason = h.daemon.machine.fault_reason
    assert reason.startswith("startup: calibration/vision setup failed: ") and "\n" not in reason
    assert f"{bad}: detector model file truncated" in reason
    await asyncio.sleep(1.0)
    assert h.wheel_speeds() == pytest.approx((0.0, 0.0), abs=1e-3)  # the wheels never moved
    await h.stop()


@pytest.mark.looptime
async def test_every_mode_change_is_logged_with_its_cause(capsys: pytest.CaptureFixture[str]) -> None:
    h = await start_daemon(robot_config(SINGLE))
    await h.wait_mode("follow", 20)
    h.daemon.request_mode("stop")
    await h.wait_mode("stopped", 2)
    await h.stop()
    lines = [line for line in capsys.readouterr().out.splitlines() if "mode change" in line]
    assert len(lines) == 3
    assert "cause='startup passed'" in lines[0] and "mode=detection" in lines[0]
    assert "cause='event: target seen at bearing" in lines[1] and "mode=follow" in lines[1]
    assert "cause=operator" in lines[2] and "mode=stopped" in lines[2] and "previous=follow" in lines[2]


@pytest.mark.looptime
async def test_cliff_event_stops_at_once_and_faults(tmp_path: Path) -> None:
    body = Path(SINGLE).read_text() + '\n[[events]]\nt_s = 3.0\nrobot = "qbot1"\nkind = "cliff"\nside = "left"\nduration_s = 2.0\n'
    h = await start_daemon(robot_config(write_scenario(tmp_path, body)))
    await h.wait_mode("detection", 3)
    assert abs(h.wheel_speeds()[0]) > 0.0 or h.daemon.last_command.angular_radps != 0.0
    await h.wait_for(lambda: h.daemon.safety.triggered, 5, step_s=0.005)
    # The safety task stops the base at once: well before the next 20 ms control tick matters.
    await asyncio.sleep(0.005)
    assert h.wheel_speeds() == pytest.approx((0.0, 0.0), abs=1e-3)
    await h.wait_mode("fault", 1)
    assert h.daemon.machine is not None and h.daemon.machine.fault_reason == "safety: cliff_left"
    with pytest.raises(RequestError, match="safety sensor active: cliff_left"):
        h.daemon.request_mode("detect")
    await h.wait_for(lambda: not h.daemon.safety.triggered, 5)
    assert h.daemon.request_mode("detect") == "detection"  # the operator decides when to go on
    await h.wait_mode("detection", 2)
    await h.stop()
