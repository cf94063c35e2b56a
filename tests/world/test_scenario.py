"""Scenario files: the shipped ones validate, and every kind of mistake is one located error."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from qbotd.config import load_fleet_config
from qbotd.core.errors import ConfigError
from qbotd.testing.checkout import REPO
from qbotd.testing.cli import run_qbotd
from qbotd.world.scenario import CircleMotion, default_scenario_path, load_scenario, resolve_scenario_path

GOOD = """
name = "t"
[room]
min_x_m = -3.0
min_y_m = -3.0
max_x_m = 3.0
max_y_m = 3.0
[[robots]]
name = "qbot1"
[target]
motion = { kind = "circle", radius_m = 0.6, speed_mps = 0.3 }
"""


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "scenario.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("name", ["demo", "single", "chamber", "clutter"])
def test_shipped_scenarios_validate(name: str) -> None:
    scenario = load_scenario(name)
    assert scenario.name == name
    assert scenario.robots


def test_demo_matches_fleet_start_poses() -> None:
    demo = load_scenario(default_scenario_path())
    fleet = load_fleet_config(REPO / "config" / "fleet.toml")
    assert [r.name for r in demo.robots] == [m.id for m in fleet.robots]
    for robot, member in zip(demo.robots, fleet.robots):
        pose = member.start_pose
        assert (robot.x_m, robot.y_m, robot.theta_deg) == (pose.x_m, pose.y_m, pose.theta_deg)
    motion = demo.target.motion
    assert isinstance(motion, CircleMotion) and motion.speed_mps == 0.3
    assert demo.target.diameter_m == 0.24


def test_default_and_bare_names_resolve() -> None:
    assert resolve_scenario_path("") == default_scenario_path()
    assert resolve_scenario_path("chamber") == default_scenario_path().parent / "chamber.toml"
    assert load_scenario("").name == "demo"


BAD = [
    (GOOD.replace('name = "qbot1"', 'name = "qbot1"\ncolour = [1, 2, 3]'), "robots[0].colour: unknown key"),
    (GOOD.replace("speed_mps = 0.3", "speed_mps = 0.9"), "target.motion.speed_mps: expected a float <= 0.7, got 0.9"),
    (GOOD.replace('kind = "circle"', 'kind = "spiral"'), "target.motion.kind"),
    (GOOD.replace("max_x_m = 3.0", 'max_x_m = "far"'), "room.max_x_m: expected a float"),
    (GOOD.replace('[[robots]]\nname = "qbot1"', '[[robots]]\nname = "qbot1"\nx_m = 5.0'), "robots[0]: start (5.0, 0.0) is not inside the room"),
    (GOOD + '[[robots]]\nname = "qbot1"\n', "robots[1].name: duplicate robot name 'qbot1'"),
    (GOOD + '[[robots]]\nname = "qbot2"\nx_m = 0.3\n', "robots[1]: start (0.3, 0.0) overlaps robots[0] (qbot1): centres 0.30 m apart, two bases need 0.35 m"),
    (GOOD + "[chamber]\nradius_m = 2.0\n", "room: expected exactly one of [room] or [chamber]"),
    (GOOD.replace("radius_m = 0.6", "radius_m = 2.95"), "target.motion: the circle path leaves the room"),
    (GOOD + "[[lighting]]\nt_s = 5.0\nlevel = 1.0\n[[lighting]]\nt_s = 1.0\nlevel = 0.5\n", "lighting[1].t_s: expected the schedule sorted by t_s"),
    (GOOD + '[[events]]\nt_s = 1.0\nrobot = "qbot9"\nkind = "cliff"\n', "events[0].robot: unknown robot 'qbot9'"),
    (GOOD + '[[events]]\nt_s = 1.0\nrobot = "qbot1"\nkind = "meteor"\n', "events[0].kind"),
    (GOOD + "[[distractors]]\nx_m = 1.0\ny_m = 1.0\ncolor = [235, 205, 30]\n", "distractors[0].color: expected a colour different"),
    (GOOD + "[noise]\nslip_fraction = -0.1\n", "noise.slip_fraction: expected a float >= 0.0"),
    (GOOD.replace("[target]", "[target]\ncolor = [300, 0, 0]"), "target.color[0]: expected a int <= 255"),
    ("[room\n", "invalid TOML"),
]


@pytest.mark.parametrize(("text", "expected"), BAD)
def test_bad_scenarios_name_file_and_key(tmp_path: Path, text: str, expected: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    message = str(info.value)
    assert message.startswith(f"{path}: "), message
    assert expected in message, message
    assert "\n" not in message


def test_missing_file_is_clear(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="file not found"):
        load_scenario(tmp_path / "nope.toml")


def test_good_base_text_is_valid(tmp_path: Path) -> None:
    scenario = load_scenario(_write(tmp_path, GOOD))
    assert scenario.room is not None and math.isclose(scenario.room.max_x_m, 3.0)


@pytest.mark.parametrize(("text", "expected"), [BAD[1], BAD[4], BAD[-1]])
def test_cli_reports_bad_scenario_in_one_line(tmp_path: Path, text: str, expected: str) -> None:
    path = _write(tmp_path, text)
    result = run_qbotd(["world", "--scenario", str(path), "--bind", "tcp://127.0.0.1:0", "--duration", "0.1"])
    assert result.returncode != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert expected in lines[0] and str(path) in lines[0]
    assert "Traceback" not in result.stderr
