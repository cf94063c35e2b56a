"""A plain (non-editable) install works: build the sdist and wheel, install the wheel into a fresh
venv and run the commands a new user runs first, from a directory outside the repository.

``python -m build --no-isolation`` builds the sdist and then the wheel *from the sdist*, so a file
missing from either fails here.  It runs with the test environment's setuptools and build (the
``test`` extra), not a downloaded build environment.  The fresh venv has no pip of its own: the test
environment's pip installs into it (``pip --python``), the dependencies resolved as for any user,
bytecode compilation skipped (``--no-compile``) to keep the test short.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tarfile
import tomllib
import zipfile
from dataclasses import dataclass
from pathlib import Path

import pytest

from qbotd import __version__
from qbotd.testing.checkout import DATA, REPO

pytestmark = pytest.mark.slow

MAPPING: dict[str, str] = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
"""Package → folder (``qbotd.defaults`` → ``config``)."""
IMAGE = DATA / "robocup-msl" / "20190606" / "r2" / "cam0_20190606_204236.jpg"
"""A real camera image from ../shared/data (608 x 800)."""


@dataclass(frozen=True)
class Built:
    wheel: Path
    sdist: Path
    venv: Path
    elsewhere: Path

    @property
    def qbotd(self) -> Path:
        return self.venv / "bin" / "qbotd"

    def run(self, *args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
        """The installed console script, from outside the repository, with no config in the environment."""
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "QBOTD_CONFIG", "QBOTD_FLEET", "VIRTUAL_ENV")}
        env["PATH"] = f"{self.venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
        return subprocess.run([str(self.qbotd), *args], capture_output=True, text=True, timeout=timeout, cwd=self.elsewhere, env=env)


def _tracked_files() -> list[str]:
    """What a clean clone holds (plus new files not yet committed): the build must need nothing else."""
    out = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
        capture_output=True, text=True, cwd=REPO, timeout=60, check=True,
    )
    return [p for p in out.stdout.splitlines() if (REPO / p).is_file()]


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Built:
    root = tmp_path_factory.mktemp("wheel")
    src, dist, venv, elsewhere = root / "src", root / "dist", root / "venv", root / "elsewhere"
    for rel in _tracked_files():
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / rel, src / rel)
    elsewhere.mkdir()
    build = subprocess.run(
        [sys.executable, "-m", "build", "--no-isolation", "--outdir", str(dist), str(src)],
        capture_output=True, text=True, timeout=300,
    )
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    # "Package would be ignored" and friends: setuptools' warnings about the layout are bugs here.
    assert "would be ignored" not in build.stdout + build.stderr
    (wheel,) = dist.glob("qbotd-*.whl")
    (sdist,) = dist.glob("qbotd-*.tar.gz")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    install = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install",
         "--quiet", "--no-compile", "--disable-pip-version-check", str(wheel)],
        capture_output=True, text=True, timeout=900,
    )
    assert install.returncode == 0, install.stdout[-3000:] + install.stderr[-3000:]
    return Built(wheel, sdist, venv, elsewhere)


def test_the_wheel_carries_every_data_file_and_no_secret(built: Built) -> None:
    names = set(zipfile.ZipFile(built.wheel).namelist())
    data_dir = f"qbotd-{__version__}.data/data"
    for rel in _tracked_files():
        top, _, rest = rel.partition("/")
        package = next((p for p, folder in MAPPING.items() if folder == top), None)
        if package is not None and rest and not rel.endswith(".py"):
            assert f"{package.replace('.', '/')}/{rest}" in names, f"{rel} is not in the wheel"
    for unit in ("qbotd@.service", "60-kobuki.rules", "qbotd.sysusers.conf"):
        assert f"{data_dir}/share/qbotd/systemd/{unit}" in names
    assert f"{data_dir}/share/doc/qbotd/daemon.md" in names
    assert not [n for n in names if "key_secret" in n or n.endswith(".key") or "__pycache__" in n]


def test_the_sdist_holds_the_sources_of_the_defaults_and_units(built: Built) -> None:
    with tarfile.open(built.sdist) as tar:
        names = {n.split("/", 1)[1] for n in tar.getnames() if "/" in n}
    assert {"config/robot.toml", "config/fleet.toml", "config/scenarios/demo.toml", "systemd/qbotd@.service",
            "systemd/60-kobuki.rules", "docs/daemon.md", "pyproject.toml"} <= names


def test_units_and_rule_land_under_the_venvs_share(built: Built) -> None:
    """docs/daemon.md copies them from ``<venv>/share/qbotd/systemd/``: the repository's files, byte for byte."""
    for unit in ("qbotd@.service", "60-kobuki.rules", "qbotd.sysusers.conf"):
        assert (built.venv / "share" / "qbotd" / "systemd" / unit).read_bytes() == (REPO / "systemd" / unit).read_bytes()


def test_the_installed_package_is_the_wheel_not_the_checkout(built: Built) -> None:
    out = subprocess.run(
        [str(built.venv / "bin" / "python"), "-c",
         "import qbotd, qbotd.defaults, importlib.metadata as m; print(qbotd.__file__); "
         "print(qbotd.defaults.__file__); print(m.version('qbotd'))"],
        capture_output=True, text=True, timeout=60, cwd=built.elsewhere, env={"PATH": os.environ.get("PATH", "")},
    )
    assert out.returncode == 0, out.stderr
    module, data, version = out.stdout.splitlines()
    site = built.venv / "lib"
    assert Path(module).is_relative_to(site) and Path(data).is_relative_to(site)
    assert version == __version__


def test_version_and_config_check_use_the_packaged_defaults(built: Built) -> None:
    version = built.run("--version")
    assert version.returncode == 0 and version.stdout.strip() == f"qbotd {__version__}"
    check = built.run("config", "check")
    assert check.returncode == 0, check.stderr
    used = Path(check.stdout.strip().removeprefix("config OK: "))
    if Path("/etc/qbotd/robot.toml").exists():  # the documented lookup order: /etc/qbotd before the package
        assert used == Path("/etc/qbotd/robot.toml")
    else:
        assert used.is_relative_to(built.venv) and used.name == "robot.toml"
        assert used.read_bytes() == (REPO / "config" / "robot.toml").read_bytes()


def test_track_and_sim_run_on_the_packaged_defaults(built: Built) -> None:
    track = built.run("track", "--trajectory", "circle", "--controller", "dfl", "--duration", "5", "--json")
    assert track.returncode == 0, track.stderr
    result = json.loads(track.stdout)
    assert result["controller"] == "dfl" and result["duration_s"] == 5.0 and result["feasible"] is True
    sim = built.run("sim", "encircle", "--fast", "--json")
    assert sim.returncode == 0, sim.stderr
    metrics = json.loads(sim.stdout)  # the scenario and the fleet's [encircle] came from the package
    assert metrics["behavior"] == "encircle" and metrics["robots"] == 3 and metrics["collisions"] == 0


def test_vision_detect_on_a_shared_image(built: Built) -> None:
    detect = built.run("vision", "detect", str(IMAGE), "--json")
    assert detect.returncode == 0, detect.stderr
    result = json.loads(detect.stdout)
    assert result["image"] == str(IMAGE) and result["height_px"] == 800 and isinstance(result["detected"], bool)


def test_config_init_then_check_the_copies(built: Built) -> None:
    dest = built.elsewhere / "etc-qbotd"
    init = built.run("config", "init", str(dest))
    assert init.returncode == 0, init.stderr
    assert (dest / "scenarios" / "demo.toml").read_bytes() == (REPO / "config" / "scenarios" / "demo.toml").read_bytes()
    check = built.run("config", "check", "--config", str(dest / "robot.toml"), "--fleet", str(dest / "fleet.toml"))
    assert check.returncode == 0, check.stderr
    again = built.run("config", "init", str(dest))
    assert again.returncode == 2 and "exists" in again.stderr
    keys = built.run("keys", "generate")  # the packaged fleet.toml: never write keys into site-packages
    if not Path("/etc/qbotd/fleet.toml").exists():
        assert keys.returncode == 2 and "config init" in keys.stderr
