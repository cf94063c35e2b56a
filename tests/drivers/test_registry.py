"""Driver registry: built-ins found by entry point, duplicates refused, third-party plugins load."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from importlib.metadata import EntryPoint
from pathlib import Path

import pytest

from qbotd.drivers import registry


def test_builtin_drivers_are_registered() -> None:
    names = registry.available()
    assert {"fake", "qbot2"} <= set(names)
    assert names["fake"].value == "qbotd.drivers.fake.driver:FakeDriver"


def test_duplicate_name_is_an_error() -> None:
    eps = [
        EntryPoint("fake", "qbotd.drivers.fake.driver:FakeDriver", registry.GROUP),
        EntryPoint("fake", "someone_else.driver:Fake", registry.GROUP),
    ]
    with pytest.raises(registry.DriverRegistryError, match="registered twice"):
        registry.available(eps)


def test_unknown_name_lists_what_is_installed() -> None:
    with pytest.raises(registry.DriverRegistryError, match=r"unknown driver 'nope' \(installed: .*fake"):
        registry.load_factory("nope")


def test_unloadable_entry_point_is_a_clear_error() -> None:
    eps = [EntryPoint("ghost", "qbotd_no_such_module.driver:Ghost", registry.GROUP)]
    with pytest.raises(registry.DriverRegistryError, match="driver 'ghost' cannot be loaded"):
        registry.load_factory("ghost", eps)


def test_third_party_plugin_registers_through_entry_points(tmp_path: Path) -> None:
    """A real distribution on sys.path with an entry point in ``qbotd.drivers`` is found."""
    (tmp_path / "mybot_driver.py").write_text("def make(config):\n    return ('mybot', config.robot.id)\n")
    dist = tmp_path / "mybot-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: mybot\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[qbotd.drivers]\nmybot = mybot_driver:make\n")
    script = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {str(tmp_path)!r})
        from qbotd.config import load_robot_config
        from qbotd.core.toml import parse_override
        from qbotd.drivers.registry import create_driver
        cfg = load_robot_config(None, [parse_override("robot.driver=mybot")])
        print(create_driver(cfg))
        """
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "('mybot', 'qbot1')"
