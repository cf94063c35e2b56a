"""The packaged defaults: found through importlib.resources, the lookup order, ``qbotd config init``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from qbotd.config import load_fleet_config, load_robot_config
from qbotd.core import defaults
from qbotd.testing.checkout import REPO
from qbotd.testing.cli import run_qbotd
from qbotd.world.scenario import load_scenario, resolve_scenario_path

ISOLATED = {"QBOTD_CONFIG": "", "QBOTD_FLEET": ""}


def test_the_packaged_defaults_are_the_repositorys_config_folder() -> None:
    """In a checkout (editable install) ``qbotd.defaults`` is ``config/`` itself, not a copy."""
    assert defaults.packaged_dir() == REPO / "config"
    assert defaults.is_checkout()
    names = {str(p) for p in defaults.default_files()}
    assert {"robot.toml", "fleet.toml", "scenarios/demo.toml", "scenarios/chamber.toml"} <= names
    assert names == {str(p.relative_to(REPO / "config")) for p in (REPO / "config").rglob("*.toml")}


def test_lookup_order_option_env_etc_then_packaged(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    etc = tmp_path / "etc"
    monkeypatch.setattr(defaults, "ETC_DIR", etc)
    monkeypatch.delenv("QBOTD_CONFIG", raising=False)
    monkeypatch.delenv("QBOTD_FLEET", raising=False)
    assert defaults.robot_config_path() == REPO / "config" / "robot.toml"
    assert defaults.fleet_config_path() == REPO / "config" / "fleet.toml"
    defaults.write_defaults(etc)
    assert defaults.robot_config_path() == etc / "robot.toml"
    assert defaults.fleet_config_path() == etc / "fleet.toml"
    (etc / "robot.toml").write_text('[robot]\nid = "etcbot"\n')
    assert load_robot_config(None).robot.id == "etcbot"
    env_file = tmp_path / "env.toml"
    env_file.write_text('[robot]\nid = "envbot"\n')
    monkeypatch.setenv("QBOTD_CONFIG", str(env_file))
    assert load_robot_config(None).robot.id == "envbot"
    assert load_robot_config(REPO / "config" / "robot.toml").robot.id == "qbot1"  # --config wins
    monkeypatch.setenv("QBOTD_FLEET", str(tmp_path / "missing.toml"))
    with pytest.raises(Exception, match="missing.toml"):
        load_fleet_config(None)


def test_bare_scenario_names_resolve_to_the_packaged_scenarios() -> None:
    assert resolve_scenario_path("chamber") == defaults.packaged_scenario_dir() / "chamber.toml"
    assert resolve_scenario_path("") == defaults.packaged_scenario_dir() / "demo.toml"
    assert load_scenario("chamber").chamber is not None


def test_config_init_writes_validating_copies_and_refuses_to_overwrite(tmp_path: Path) -> None:
    dest = tmp_path / "etc" / "qbotd"
    first = run_qbotd(["config", "init", str(dest), "--json"], env=ISOLATED)
    assert first.returncode == 0, first.stderr
    written = [Path(p) for p in json.loads(first.stdout)["files"]]
    assert {p.relative_to(dest) for p in written} == set(defaults.default_files())
    for path in written:
        assert path.read_bytes() == (REPO / "config" / path.relative_to(dest)).read_bytes()
    check = run_qbotd(["config", "check", "--config", str(dest / "robot.toml"), "--fleet", str(dest / "fleet.toml")])
    assert check.returncode == 0 and check.stdout.strip() == f"config OK: {dest / 'robot.toml'}, {dest / 'fleet.toml'}"

    (dest / "robot.toml").write_text('[robot]\nid = "edited"\n')
    (dest / "fleet.toml").unlink()
    again = run_qbotd(["config", "init", str(dest)], env=ISOLATED)
    assert again.returncode == 2
    assert f"{dest / 'robot.toml'} exists" in again.stderr and "nothing written" in again.stderr
    assert (dest / "robot.toml").read_text() == '[robot]\nid = "edited"\n'  # the edit survives
    assert not (dest / "fleet.toml").exists()  # and nothing else was written either
    forced = run_qbotd(["config", "init", str(dest), "--force"], env=ISOLATED)
    assert forced.returncode == 0, forced.stderr
    assert (dest / "robot.toml").read_bytes() == (REPO / "config" / "robot.toml").read_bytes()
    assert (dest / "fleet.toml").is_file()


def test_config_init_does_not_write_through_a_planted_symlink(tmp_path: Path) -> None:
    victim = tmp_path / "victim"
    victim.write_text("precious")
    dest = tmp_path / "conf"
    dest.mkdir()
    (dest / "robot.toml").symlink_to(victim)
    refused = run_qbotd(["config", "init", str(dest)], env=ISOLATED)
    assert refused.returncode == 2 and "exists" in refused.stderr
    assert run_qbotd(["config", "init", str(dest), "--force"], env=ISOLATED).returncode == 0
    assert victim.read_text() == "precious"
    assert not (dest / "robot.toml").is_symlink()


def test_config_init_into_an_unwritable_place_is_one_line(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    out = run_qbotd(["config", "init", str(blocker / "sub")], env=ISOLATED)
    assert out.returncode == 1 and out.stderr.startswith("qbotd: error: ") and "cannot write" in out.stderr
    assert "Traceback" not in out.stderr


def test_config_check_names_the_file_it_used(tmp_path: Path) -> None:
    out = run_qbotd(["config", "check"], env={"QBOTD_CONFIG": ""}, cwd=tmp_path)
    expected = Path("/etc/qbotd/robot.toml") if Path("/etc/qbotd/robot.toml").exists() else REPO / "config" / "robot.toml"
    assert out.returncode == 0 and out.stdout.strip() == f"config OK: {expected}"
