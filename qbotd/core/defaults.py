"""Where the default configs are, and how a command finds the one to use.

The defaults (``robot.toml``, ``fleet.toml``, ``scenarios/*.toml``) are package data of
``qbotd.defaults`` — the repository's top-level ``config/`` folder, mapped into the package by
``pyproject.toml`` — read with :mod:`importlib.resources`, so they are found the same way in a
checkout, an editable install and a plain ``pip install`` of the wheel.

A command that is given no file looks, in order: its option (``--config``/``--fleet``), the
environment (``$QBOTD_CONFIG``/``$QBOTD_FLEET``), ``/etc/qbotd/`` and then the packaged defaults.
``qbotd config init DIR`` writes editable copies (:func:`write_defaults`).
"""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path

PACKAGE = "qbotd.defaults"
ETC_DIR = Path("/etc/qbotd")
"""The system-wide configuration directory (``docs/daemon.md`` installs into it)."""
ROBOT_FILE = "robot.toml"
FLEET_FILE = "fleet.toml"
SCENARIOS = "scenarios"


def packaged_dir() -> Path:
    """The directory holding the packaged defaults (``config/`` in a checkout)."""
    root = files(PACKAGE)
    # setuptools installs packages unzipped and an editable install maps to the checkout, so the
    # resource root is a real directory; a zip import would need importlib.resources.as_file.
    if not isinstance(root, Path):
        raise RuntimeError(f"{PACKAGE} is not installed as a directory ({root!r}); reinstall qbotd with pip")
    return root


def packaged_scenario_dir() -> Path:
    """The packaged scenarios (bare names such as ``chamber`` resolve here)."""
    return packaged_dir() / SCENARIOS


def _lookup(env_var: str, name: str) -> Path:
    env = os.environ.get(env_var)
    if env:
        return Path(env)
    etc = ETC_DIR / name
    return etc if etc.exists() else packaged_dir() / name


def robot_config_path() -> Path:
    """``$QBOTD_CONFIG``, else ``/etc/qbotd/robot.toml`` if it exists, else the packaged default."""
    return _lookup("QBOTD_CONFIG", ROBOT_FILE)


def fleet_config_path() -> Path:
    """``$QBOTD_FLEET``, else ``/etc/qbotd/fleet.toml`` if it exists, else the packaged default."""
    return _lookup("QBOTD_FLEET", FLEET_FILE)


def is_packaged(path: Path) -> bool:
    """Whether ``path`` lies in the packaged defaults (read-only in an installed wheel)."""
    try:
        path.resolve().relative_to(packaged_dir().resolve())
    except ValueError:
        return False
    return True


def is_checkout() -> bool:
    """Whether the defaults are a source checkout's ``config/`` (yours to edit), not an installed copy."""
    return (packaged_dir().parent / "pyproject.toml").is_file()


def default_files() -> list[Path]:
    """The packaged default files, relative to :func:`packaged_dir` (what ``config init`` writes)."""
    root = packaged_dir()
    found = [root / ROBOT_FILE, root / FLEET_FILE, *sorted((root / SCENARIOS).glob("*.toml"))]
    return [p.relative_to(root) for p in found]


def write_defaults(dest: Path, *, force: bool = False) -> list[Path]:
    """Copy the packaged defaults into ``dest`` (created); returns the files written.

    Refuses, writing nothing, when any of them exists and ``force`` is false: ``FileExistsError``
    naming the first.  ``OSError`` for a destination that cannot be written.
    """
    root = packaged_dir()
    names = default_files()
    targets = [dest / name for name in names]
    existing = [t for t in targets if t.exists() or t.is_symlink()]
    if existing and not force:
        more = f" (and {len(existing) - 1} more)" if len(existing) > 1 else ""
        raise FileExistsError(f"{existing[0]} exists{more}")
    for name, target in zip(names, targets):
        target.parent.mkdir(parents=True, exist_ok=True)
        if target.is_symlink():
            target.unlink()  # never write through a planted link
        target.write_bytes((root / name).read_bytes())
    return targets
