"""Config loading: defaults validate, every kind of mistake gets one clear, located error."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

from qbotd.config import load_fleet_config, load_robot_config
from qbotd.core.errors import ConfigError
from qbotd.core.toml import parse_override
from qbotd.testing.checkout import REPO
from qbotd.testing.cli import run_qbotd


def _write(tmp_path: Path, text: str, name: str = "robot.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_shipped_configs_validate() -> None:
    robot = load_robot_config(REPO / "config" / "robot.toml")
    fleet = load_fleet_config(REPO / "config" / "fleet.toml")
    assert robot.limits.max_wheel_speed_mps == 0.7
    assert robot.control.rate_hz == 50.0
    assert [m.id for m in fleet.robots] == ["qbot1", "qbot2", "qbot3"]


def test_config_is_immutable() -> None:
    robot = load_robot_config(REPO / "config" / "robot.toml")
    with pytest.raises(AttributeError):
        robot.limits.max_wheel_speed_mps = 1.0  # type: ignore[misc]


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("[limits]\nmax_wheel_speed_mps = 0.9\n", "limits.max_wheel_speed_mps: expected a float <= 0.7, got 0.9"),
        ("[control]\nk_v = -1.0\n", "control.k_v: expected a float >= 0.0, got -1.0"),
        ("[control]\nkv = 1.0\n", "control.kv: unknown key"),
        ("[vision]\nconnectivity = 6\n", "vision.connectivity"),
        ("[vision]\nhsv_lower = [20, 100]\n", "vision.hsv_lower: expected a array of length 3, got 2"),
        ("[robot]\nid = 7\n", "robot.id: expected a str, got int"),
        ("[robot]\nid = \"Robot One\"\n", "robot.id"),
        ("[modes]\ndetection_timeout_s = 0\n", "modes.detection_timeout_s: expected a float > 0.0, got 0"),
        ("[control]\nmax_linear_mps = 0.6\n[limits]\nmax_wheel_speed_mps = 0.5\n", "control.max_linear_mps: expected <= limits.max_wheel_speed_mps"),
        ("[limits\n", "invalid TOML"),
    ],
)
def test_bad_robot_config_names_file_key_and_expectation(tmp_path: Path, text: str, expected: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_robot_config(path)
    message = str(info.value)
    assert message.startswith(str(path) + ":"), message
    assert expected in message, message


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("[start_pose]\nx_m = nan\n", "start_pose.x_m: expected a finite number, got nan"),
        ("[camera]\ncx_px = inf\n", "camera.cx_px: expected a finite number, got inf"),
        ("[control]\nk_v = inf\n", "control.k_v: expected a finite number, got inf"),  # only bounded below
        ('[start_pose]\ny_m = "-inf"\n', "start_pose.y_m: expected a finite number, got -inf"),
    ],
)
def test_nan_and_inf_are_refused_where_the_schema_has_no_range(tmp_path: Path, text: str, expected: str) -> None:
    # TOML spells nan and inf; a NaN start pose or camera centre would silently poison every
    # pose and bearing downstream.
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_robot_config(path)
    assert str(info.value) == f"{path}: {expected}"


def test_nan_overrides_and_fleet_poses_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"start_pose\.theta_deg: expected a float >= -360"):
        load_robot_config(_write(tmp_path, ""), [parse_override("start_pose.theta_deg=nan")])
    with pytest.raises(ConfigError, match=r"start_pose\.x_m: expected a finite number, got nan"):
        load_robot_config(_write(tmp_path, ""), [parse_override("start_pose.x_m=nan")])
    member = '[[robots]]\nid = "a"\npub = "tcp://127.0.0.1:1"\nrouter = "tcp://127.0.0.1:2"\n'
    path = _write(tmp_path, member + "[robots.start_pose]\nx_m = nan\n", "fleet.toml")
    with pytest.raises(ConfigError, match=r"robots\[0\]\.start_pose\.x_m: expected a finite number"):
        load_fleet_config(path)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="file not found"):
        load_robot_config(tmp_path / "nope.toml")


def test_overrides_are_validated_like_file_values(tmp_path: Path) -> None:
    path = _write(tmp_path, "")
    cfg = load_robot_config(path, [parse_override("control.standoff_m=1.2")])
    assert cfg.control.standoff_m == 1.2
    with pytest.raises(ConfigError, match="control.standoff_m"):
        load_robot_config(path, [parse_override("control.standoff_m=9")])
    with pytest.raises(ConfigError, match="expected KEY.PATH=VALUE"):
        parse_override("standoff")


def test_bare_word_override_is_a_string(tmp_path: Path) -> None:
    cfg = load_robot_config(_write(tmp_path, ""), [parse_override("robot.driver=qbot2")])
    assert cfg.robot.driver == "qbot2"


def test_fleet_duplicate_ids_and_endpoints(tmp_path: Path) -> None:
    member = '[[robots]]\nid = "a"\npub = "tcp://127.0.0.1:1"\nrouter = "tcp://127.0.0.1:2"\n'
    path = _write(tmp_path, member + member.replace(":1", ":3").replace(":2", ":4"), "fleet.toml")
    with pytest.raises(ConfigError, match=r"robots\[1\]\.id: duplicate robot id 'a'"):
        load_fleet_config(path)
    path = _write(tmp_path, member + member.replace('"a"', '"b"'), "fleet.toml")
    with pytest.raises(ConfigError, match="used twice"):
        load_fleet_config(path)


@pytest.mark.parametrize(("port", "why"), [("70000", "port 70000 is outside 1–65535"), ("0", "port 0 is outside 1–65535"), ("http", "numeric port")])
def test_fleet_tcp_ports_must_be_real_ports(tmp_path: Path, port: str, why: str) -> None:
    # libzmq takes :70000 as :4464 without a word, so a typo would serve on a port nobody dials.
    member = f'[[robots]]\nid = "a"\npub = "tcp://127.0.0.1:{port}"\nrouter = "tcp://127.0.0.1:2"\n'
    with pytest.raises(ConfigError, match=rf"robots\[0\]\.pub: tcp://127\.0\.0\.1:{port}: .*{why}"):
        load_fleet_config(_write(tmp_path, member, "fleet.toml"))


def test_fleet_endpoint_must_be_a_zmq_address(tmp_path: Path) -> None:
    path = _write(tmp_path, '[[robots]]\nid = "a"\npub = "127.0.0.1:1"\nrouter = "tcp://x:2"\n', "fleet.toml")
    with pytest.raises(ConfigError, match=r"robots\[0\]\.pub"):
        load_fleet_config(path)


@pytest.mark.parametrize(
    "text",
    ["[limits]\nmax_wheel_speed_mps = 0.9\n", "[nonsense]\n", "not toml at all ["],
)
def test_cli_reports_config_errors_in_one_line(tmp_path: Path, text: str) -> None:
    path = _write(tmp_path, text)
    result = run_qbotd(["config", "check", "--config", str(path)])
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(f"qbotd: error: {path}:")
    assert "Traceback" not in result.stderr


def test_cli_set_flag_overrides_file(tmp_path: Path) -> None:
    path = _write(tmp_path, "[control]\nstandoff_m = 1.0\n")
    result = run_qbotd(["config", "show", "--config", str(path), "--set", "control.standoff_m=1.5"])
    assert result.returncode == 0, result.stderr
    assert '"standoff_m": 1.5' in result.stdout


def test_shipped_robot_toml_documents_the_defaults() -> None:
    """config/robot.toml lists every key with its default value, so reading it tells the truth."""
    import tomllib

    import msgspec

    from qbotd.config.robot import ASSEMBLED, RobotConfig
    from qbotd.drivers.fake.driver import FakeSettings
    from qbotd.drivers.qbot2.driver import QBot2Settings

    shipped = tomllib.loads((REPO / "config" / "robot.toml").read_text())
    defaults = {k: v for k, v in msgspec.to_builtins(RobotConfig()).items() if k not in ASSEMBLED}
    # the built-in drivers' own tables, with their own structs' defaults
    defaults |= {"fake": msgspec.to_builtins(FakeSettings()), "qbot2": msgspec.to_builtins(QBot2Settings())}
    assert set(shipped) == set(defaults)
    for section, values in defaults.items():
        assert set(shipped[section]) == set(values), f"[{section}] keys differ from the schema"
        for key, value in values.items():
            expected = list(value) if isinstance(value, tuple) else value
            assert shipped[section][key] == expected, f"{section}.{key}: file {shipped[section][key]!r}, default {expected!r}"


def test_fleet_ring_too_small_for_its_robots(tmp_path: Path) -> None:
    """10 robots on a 1 m ring are 0.62 m apart: less than 0.45 m plus the point-ahead offsets."""
    members = "".join(
        f'[[robots]]\nid = "r{i}"\npub = "tcp://127.0.0.1:{6000 + i}"\nrouter = "tcp://127.0.0.1:{7000 + i}"\n'
        for i in range(10)
    )
    path = _write(tmp_path, f"[encircle]\nradius_m = 1.0\n{members}", "fleet.toml")
    with pytest.raises(ConfigError, match=r"encircle.radius_m: 1.0 m is too small for 10 robots"):
        load_fleet_config(path)
    load_fleet_config(_write(tmp_path, f"[encircle]\nradius_m = 1.5\n{members}", "fleet.toml"))


def test_config_show_sends_fleet_overrides_to_the_fleet_file(capsys: pytest.CaptureFixture[str]) -> None:
    # --set fleet.KEY=VALUE used to reach the robot loader too ("fleet: unknown key") and the fleet
    # loader unstripped, so no fleet override could ever be checked.
    import json

    from qbotd.cli import main

    fleet = str(REPO / "config" / "fleet.toml")
    assert main(["config", "show", "--fleet", fleet, "--set", "fleet.mesh.rate_hz=5", "--set", "control.standoff_m=1.1"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["fleet"]["mesh"]["rate_hz"] == 5.0 and shown["robot"]["control"]["standoff_m"] == 1.1
    assert main(["config", "check", "--fleet", fleet, "--set", "fleet.mesh.rate_hz=500"]) == 2
    assert "mesh.rate_hz: expected a float <= 200.0, got 500" in capsys.readouterr().err
    assert main(["config", "check", "--set", "fleet.mesh.rate_hz=5"]) == 2
    assert "needs --fleet FILE" in capsys.readouterr().err


def test_config_check_with_a_fleet_applies_and_checks_the_start_pose(capsys: pytest.CaptureFixture[str]) -> None:
    # `qbotd run --fleet` starts a robot at its [[robots]] start_pose and refuses a different one
    # in robot.toml; `config check --fleet` now says so before a robot is started with it.
    import json

    from qbotd.cli import main

    fleet = str(REPO / "config" / "fleet.toml")  # qbot2 starts at (1.5, 0.5), 180°
    assert main(["config", "show", "--fleet", fleet, "--set", "robot.id=qbot2"]) == 0
    assert json.loads(capsys.readouterr().out)["robot"]["start_pose"] == {"x_m": 1.5, "y_m": 0.5, "theta_deg": 180.0}
    assert main(["config", "check", "--fleet", fleet, "--set", "robot.id=qbot2", "--set", "start_pose.x_m=2.0"]) == 2
    err = capsys.readouterr().err.strip()
    assert "robots[1].start_pose" in err and "give it in one place" in err and "\n" not in err
    assert main(["config", "check", "--fleet", fleet, "--set", "robot.id=qbot9"]) == 2
    assert "'qbot9' is not listed" in capsys.readouterr().err


def test_a_drivers_own_table_is_validated_by_the_driver_with_located_errors(tmp_path: Path) -> None:
    """[fake] and [qbot2] are the drivers' own: kept as read by the loader, validated by each
    driver's own struct, errors located like the file's and raised as ConfigError."""
    from qbotd.drivers.fake.driver import FakeDriver
    from qbotd.drivers.qbot2.driver import QBot2Driver

    path = tmp_path / "robot.toml"
    path.write_text('[fake]\nseed = -1\n[qbot2]\ndevcie = "/dev/ttyUSB0"\n')
    config = load_robot_config(path)
    assert config.drivers == {"fake": {"seed": -1}, "qbot2": {"devcie": "/dev/ttyUSB0"}}
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(path))}: fake\.seed: expected a int >= 0, got -1$"):
        FakeDriver.check_config(config)
    qbot2 = load_robot_config(path, [("robot.driver", "qbot2"), ("camera.kind", "none")])
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(path))}: qbot2\.devcie: unknown key"):
        QBot2Driver.check_config(qbot2)


def test_a_table_no_installed_driver_claims_is_an_unknown_key(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text("[fakee]\nseed = 1\n")
    with pytest.raises(ConfigError, match=r"fakee: unknown key"):
        load_robot_config(path)
    path.write_text('drivers = { fake = { seed = 1 } }\n')
    with pytest.raises(ConfigError, match=r"drivers: unknown key"):
        load_robot_config(path)


def test_camera_kind_is_open_and_each_driver_says_what_it_serves(tmp_path: Path) -> None:
    from qbotd.drivers.fake.driver import FakeDriver
    from qbotd.drivers.qbot2.driver import QBot2Driver

    config = load_robot_config(None, [("camera.kind", "lidar")])  # any well-formed name loads
    with pytest.raises(ConfigError, match=r"camera\.kind: the fake driver serves fake or none, got 'lidar'"):
        FakeDriver.check_config(config)
    with pytest.raises(ConfigError, match=r"cannot be used with the qbot2 driver"):
        QBot2Driver.check_config(config)
    with pytest.raises(ConfigError, match=r"camera\.kind"):
        load_robot_config(None, [("camera.kind", "Not A Name")])


def test_config_check_validates_the_selected_drivers_table(tmp_path: Path, qbotd_cli: Any) -> None:
    path = tmp_path / "robot.toml"
    path.write_text("[fake]\nseed = -3\n")
    bad = qbotd_cli(["config", "check", "--config", str(path)])
    assert bad.returncode == 2 and "fake.seed: expected a int >= 0, got -3" in bad.stderr
    shown = qbotd_cli(["config", "show", "--config", str(REPO / "config" / "robot.toml")])
    assert shown.returncode == 0, shown.stderr
    assert json.loads(shown.stdout)["robot"]["fake"] == {"scenario": "", "world_endpoint": "", "name": "", "seed": 0}
