"""Live parameters: validated like robot.toml, refused with the reason where unsafe, applied at the
next control tick, logged and recorded; ``--persist`` writes the override file the next start reads."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path
from typing import Any

import pytest

from qbotd.config.robot import load_robot_config, override_path
from qbotd.core.errors import ConfigError
from qbotd.core.geometry import Pose2D
from qbotd.daemon.app import DaemonOptions
from qbotd.daemon.control_socket import request
from qbotd.daemon.params import describe, validate
from qbotd.telemetry.sink import NullSink
from qbotd.testing.checkout import REPO
from qbotd.testing.daemon import HIDDEN_BALL as HIDDEN
from qbotd.testing.daemon import robot_config, start_daemon, write_scenario


class Recorder(NullSink):
    def __init__(self) -> None:
        self.records: list[tuple[str, dict[str, Any]]] = []

    def record(self, topic: str, stamp_s: float, payload: Any) -> None:
        self.records.append((topic, dict(payload)))


def test_values_are_checked_as_the_config_file_checks_them() -> None:
    config = load_robot_config(REPO / "config" / "robot.toml")
    cases: list[tuple[str, Any, str]] = [
        ("control.k_v", -1.0, "param: control.k_v: expected a float >= 0.0, got -1.0"),
        ("control.max_linear_mps", 0.9, "param: control.max_linear_mps: expected a float <= 0.7, got 0.9"),
        ("vision.hsv_lower", [1, 2], "param: vision.hsv_lower: expected a array of length 3, got 2"),
        ("control.obstacle_stop_m", 2.0, "param: control.obstacle_stop_m: expected <= control.obstacle_slow_m, got 2.0 > 0.9"),
        ("control.k_v", math.nan, "param: control.k_v: expected a float >= 0.0, got nan"),
    ]
    for key, value, message in cases:
        with pytest.raises(ConfigError) as info:
            validate(config, [(key, value)])
        assert str(info.value) == message
        # the same value in a file gets the same words, naming the file instead
        with pytest.raises(ConfigError) as from_file:
            load_robot_config(REPO / "config" / "robot.toml", [(key, value)])
        assert str(from_file.value).split(": ", 1)[1] == message.split(": ", 1)[1]


@pytest.mark.parametrize(
    ("key", "why"),
    [
        ("robot.driver", "identity"),
        ("qbot2.device", "serial port"),
        ("limits.max_wheel_speed_mps", "limits"),
        ("camera.rate_hz", "camera is opened"),
        ("control.rate_hz", "loop's rate"),
    ],
)
def test_unsafe_keys_are_refused_with_the_reason(key: str, why: str) -> None:
    config = load_robot_config(REPO / "config" / "robot.toml")
    with pytest.raises(ConfigError, match=f"param: {key}: not changeable while running: .*{why}"):
        validate(config, [(key, "x" if key.startswith(("robot", "serial")) else 1.0)])
    row = describe(config, [key])[0]
    assert row["live"] is False and why in row["reason"]
    assert describe(config, ["camera.tilt_deg"])[0]["live"] is True


@pytest.mark.looptime
async def test_set_through_the_socket_changes_the_search_turn_at_the_next_tick(tmp_path: Path) -> None:
    sock = tmp_path / "q.sock"
    cfg_path = tmp_path / "robot.toml"
    cfg_path.write_text('[robot]\nid = "qbot1"\n')
    sink = Recorder()
    config = robot_config(write_scenario(tmp_path, HIDDEN))
    h = await start_daemon(
        config, sink=sink, options=DaemonOptions(vision_inline=True, socket_path=sock, config_path=cfg_path)
    )
    try:
        await h.wait_mode("detection", 10.0)
        await h.wait_for(lambda: abs(h.daemon.last_command.angular_radps) > 0.9, 5.0)
        assert h.daemon.last_command.angular_radps == pytest.approx(1.0)
        loop = asyncio.get_running_loop()
        reply = await loop.run_in_executor(
            None, request, sock, {"cmd": "param", "op": "set", "set": ["control.search_rate_radps=0.4"], "persist": True}
        )
        assert reply["ok"], reply
        assert reply["result"]["changed"] == [{"key": "control.search_rate_radps", "old": 1.0, "new": 0.4}]
        ticks = h.daemon.loop.stats.ticks
        await h.wait_for(lambda: h.daemon.loop.stats.ticks >= ticks + 2, 1.0, step_s=0.001)
        assert h.daemon.mode == "detection"
        assert h.daemon.last_command.angular_radps == pytest.approx(0.4)  # same detection episode, new rate
        assert h.daemon.config.control.search_rate_radps == 0.4
        # refused: the reply says why and nothing changes
        bad = await loop.run_in_executor(None, request, sock, {"cmd": "param", "op": "set", "set": ["control.k_v=-2"]})
        assert bad == {"ok": False, "error": "param: control.k_v: expected a float >= 0.0, got -2"}
        got = await loop.run_in_executor(None, request, sock, {"cmd": "param", "op": "get", "keys": ["control.k_v"]})
        assert got["result"]["params"][0]["value"] == 1.2
        assert ("/qbot1/params", {"key": "control.search_rate_radps", "old": 1.0, "new": 0.4, "source": "socket"}) in sink.records
    finally:
        await h.stop()
    saved = override_path(cfg_path)
    assert saved == tmp_path / "robot.overrides.toml"
    assert load_robot_config(cfg_path).control.search_rate_radps == 0.4  # the next start reads it


def test_a_bad_override_file_is_named_in_the_error(tmp_path: Path) -> None:
    cfg = tmp_path / "robot.toml"
    cfg.write_text("")
    override_path(cfg).write_text("[control]\nk_v = -1.0\n")
    with pytest.raises(ConfigError, match=r"robot\.overrides\.toml: control\.k_v: expected a float >= 0\.0, got -1\.0"):
        load_robot_config(cfg)


@pytest.mark.looptime
async def test_new_colour_thresholds_reach_the_vision_pipeline(tmp_path: Path) -> None:
    """Tuning the colour model live: thresholds that exclude the (yellow) ball lose it, the old ones find it again."""
    h = await start_daemon(robot_config(REPO / "config" / "scenarios" / "single.toml", ("modes.initial_mode", "stopped")))
    try:
        await h.wait_mode("stopped", 10.0)
        seen = lambda: h.daemon.latest is not None and h.daemon.latest.local.target.detected  # noqa: E731
        h.world.place(h.name, Pose2D(0.0, 0.0, math.atan2(h.world.target().y_m, h.world.target().x_m)))
        await h.wait_for(seen, 5.0)
        old = h.daemon.pipeline
        h.daemon.params.submit([("vision.hsv_lower", [100, 100, 40]), ("vision.hsv_upper", [130, 255, 255])], "test")
        await h.wait_for(lambda: h.daemon.pipeline is not old, 2.0, step_s=0.01)
        await h.wait_for(lambda: not seen(), 2.0)
        h.daemon.params.submit([("vision.hsv_lower", [20, 100, 40]), ("vision.hsv_upper", [35, 255, 255])], "test")
        await h.wait_for(seen, 2.0)
    finally:
        await h.stop()
