"""One error root: every exception qbotd defines derives from ``QbotdError``, and the CLI turns
any of them into one line on stderr and the error's exit code."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest

from qbotd.cli import main
from qbotd.core.errors import ConfigError, QbotdError

OPTIONAL = {"freenect"}
"""Third-party modules some qbotd modules import at top level only when installed."""


def _qbotd_modules() -> list[str]:
    """Every module of the installed package (drivers/ and behaviors/ are mapped in by setuptools,
    outside qbotd/, so they are walked from their own packages)."""
    names = []
    roots = [importlib.import_module(name) for name in ("qbotd", "qbotd.drivers", "qbotd.behaviors")]
    infos = [info for root in roots for info in pkgutil.walk_packages(root.__path__, f"{root.__name__}.")]
    for info in infos:
        if info.name.endswith("__main__"):
            continue
        try:
            importlib.import_module(info.name)
        except ModuleNotFoundError as exc:
            if exc.name in OPTIONAL:
                continue
            raise
        names.append(info.name)
    return names


def test_every_qbotd_exception_derives_from_the_root() -> None:
    modules = _qbotd_modules()
    assert "qbotd.drivers.registry" in modules and "qbotd.behaviors.modes" in modules
    found = {}
    for name in modules:
        for _, cls in inspect.getmembers(importlib.import_module(name), inspect.isclass):
            if issubclass(cls, BaseException) and cls.__module__ == name:
                found[f"{name}.{cls.__qualname__}"] = cls
    assert len(found) >= 15, sorted(found)
    strays = sorted(qualname for qualname, cls in found.items() if not issubclass(cls, QbotdError))
    assert not strays, f"derive these from qbotd.core.errors.QbotdError: {strays}"


def test_the_root_carries_an_exit_code() -> None:
    assert QbotdError("x").exit_code == 1
    assert QbotdError("x", exit_code=3).exit_code == 3
    assert ConfigError("robot.toml: limits: bad").exit_code == 2


@pytest.mark.parametrize(
    ("argv", "code", "says"),
    [
        (["plot", "/nonexistent/run.mcap"], 1, "No such file"),  # RecordingError
        (["status", "--socket", "/nonexistent/qbotd.sock"], 1, "no qbotd daemon is running"),  # DaemonNotRunning
        (["config", "check", "--set", "limits.wheel_base_m=9"], 2, "limits.wheel_base_m"),  # ConfigError
    ],
)
def test_the_cli_prints_one_line_and_the_errors_exit_code(
    argv: list[str], code: int, says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == code
    err = capsys.readouterr().err
    assert err.startswith("qbotd: error: ") and says in err
    assert err.count("\n") == 1 and "Traceback" not in err
