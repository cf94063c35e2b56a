"""The fleet in simulation: encirclement, re-spacing when a robot is lost and returns, no
collisions with 10 robots, the daemon engine and the CLI's JSON."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from qbotd.behaviors.encircle import EncircleParams
from qbotd.behaviors.fleet_modes import FleetSettings
from qbotd.config.fleet import load_fleet_config
from qbotd.sim.fleet import FleetSim, Kill, SimOptions, SimResult
from qbotd.testing.checkout import REPO
from qbotd.testing.cli import run_qbotd


@pytest.fixture
def static_scenario(tmp_path: Path) -> str:
    text = (REPO / "config/scenarios/demo.toml").read_text()
    lines = [("motion = { kind = \"static\", x_m = 0.0, y_m = 0.0 }" if ln.startswith("motion") else ln) for ln in text.splitlines()]
    path = tmp_path / "static.toml"
    path.write_text("\n".join(lines))
    return str(path)


def _spacing_at(result: SimResult, t_s: float) -> tuple[int, float]:
    """(robots alive, worst spacing error in degrees) at the sample nearest ``t_s``."""
    t, n, err = min(result.spacing_trace, key=lambda row: abs(row[0] - t_s))
    return n, err


@pytest.mark.slow
def test_encircles_a_still_target(static_scenario: str) -> None:
    r = FleetSim(SimOptions(robots=3, duration_s=20, settle_s=12, scenario=static_scenario)).run()
    assert r.radius_error_rms_m < 0.03
    assert r.spacing_error_max_deg < 5.0
    assert r.collisions == 0 and r.min_separation_m >= 0.45
    assert r.target_estimate_error_rms_m < 0.05


@pytest.mark.slow
def test_respacing_when_a_robot_is_lost_and_returns(static_scenario: str) -> None:
    kill = Kill("qbot3", 15.0, 27.0)
    r = FleetSim(SimOptions(robots=3, duration_s=38, settle_s=0, scenario=static_scenario, kills=(kill,))).run()
    n, err = _spacing_at(r, 14.5)
    assert n == 3 and err < 5.0  # 120° before
    n, err = _spacing_at(r, 15.0 + 10.0)
    assert n == 2 and err < 10.0  # the two left re-spaced to 180° within 10 s
    n, err = _spacing_at(r, 27.0 + 10.0)
    assert n == 3 and err < 10.0  # and made room again within 10 s of its return
    assert r.collisions == 0


@pytest.mark.slow
def test_ten_robots_do_not_collide() -> None:
    """The approach (everyone converging on the ring) is where collisions would happen; the
    100-seed run is in docs/fleet.md."""
    settings = replace(FleetSettings(), encircle=EncircleParams(radius_m=1.5))
    r = FleetSim(SimOptions(robots=10, duration_s=12, settle_s=0, seed=7), settings).run()
    assert r.collisions == 0, r.collision_kinds
    assert r.min_separation_m >= 0.45


def test_a_killed_robot_is_off_the_floor_until_it_returns() -> None:
    """Killed, it is neither simulated nor collided with nor seen (not pushed back in at a wall);
    back, it stands where it was taken off."""
    sim = FleetSim(SimOptions(robots=3, duration_s=3, settle_s=0, kills=(Kill("qbot3", 1.0),)))
    sim.run()
    assert not sim.world.present("qbot3")
    assert "qbot3" not in [c.name for c in sim.world.scene("qbot1").cylinders]
    assert sim.world.counters["robot_wall"] == 0
    parked = sim.world.pose("qbot3")
    back = FleetSim(SimOptions(robots=3, duration_s=1.2, settle_s=0, kills=(Kill("qbot3", 1.0, 1.2),)))
    back.run()
    assert back.world.present("qbot3") and back.agents["qbot3"].boot == 1
    assert back.world.pose("qbot3") == parked


def test_messages_go_through_the_wire_format() -> None:
    r = FleetSim(SimOptions(robots=3, duration_s=2, settle_s=0)).run()
    assert r.messages == pytest.approx(3 * 2 * 20, abs=6)
    assert r.mesh_dropped == 0


@pytest.mark.slow
def test_real_daemons_in_one_process_enter_encircle() -> None:
    from qbotd.sim.daemons import run_daemons

    r = run_daemons(SimOptions(robots=3, duration_s=12, settle_s=0), load_fleet_config())
    assert r.modes == {"qbot1": "encircle", "qbot2": "encircle", "qbot3": "encircle"}
    assert r.collisions == 0
    assert math.isfinite(r.realtime_factor) and r.realtime_factor > 1.0


def test_cli_json_has_the_metrics() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "qbotd", "sim", "encircle", "--fast", "--duration", "4", "--settle", "2", "--json"],
        capture_output=True, text=True, timeout=120, check=True,
    )
    data = json.loads(out.stdout)
    for key in ("radius_error_rms_m", "spacing_error_max_deg", "min_separation_m", "collisions",
                "target_estimate_error_rms_m", "realtime_factor", "settle_s"):
        assert key in data
    assert data["settle_s"] == 2.0 and data["collisions"] == 0


def test_cli_rejects_bad_arguments() -> None:
    out = subprocess.run([sys.executable, "-m", "qbotd", "sim", "encircle", "--fast", "--kill", "qbot9@3"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "qbot9" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.parametrize(("radius", "why"), [("0.1", "expected a float > 0.2"), ("0.3", "too small for 3 robots")])
def test_cli_radius_goes_through_the_fleet_schema(radius: str, why: str) -> None:
    # --radius used to replace encircle.radius_m past validation: a ring the config refuses
    # (neighbours closer than the barrier's pair distance) ran and printed metrics, exit 0.
    # (A subprocess, like every CLI test that configures logging: in-process, `sim` would leave
    # structlog's cached loggers filtering at its "warning" level for the tests after it.)
    out = run_qbotd(["sim", "encircle", "--fast", "--duration", "1", "--settle", "0.5", "--radius", radius])
    assert out.returncode == 2, out.stdout + out.stderr
    err = out.stderr.strip()
    assert "encircle.radius_m" in err and why in err and "\n" not in err


@pytest.mark.parametrize(
    "args",
    [["sim", "encircle", "--fast", "--duration", "1"], ["demo", "--duration", "2", "--settle", "3", "--no-record"]],
    ids=["sim", "demo"],
)
def test_settle_past_the_end_is_a_usage_error(args: list[str], tmp_path: Path) -> None:
    # Metrics are taken after --settle: past the end they were NaN, printed "after 20.0 s" of a
    # 1 s run with exit 0 (the demo started a world and three daemons first).
    extra = ["--out", str(tmp_path / "demo")] if args[0] == "demo" else []
    out = run_qbotd([*args, *extra])
    assert out.returncode == 2, out.stdout + out.stderr
    assert "must be below --duration" in out.stderr
    assert not (tmp_path / "demo").exists()


def test_cli_ring_check_counts_the_simulated_robots() -> None:
    # fleet.toml lists 3 robots, so its own ring check passes at 1 m; 10 simulated robots on it are
    # 0.62 m apart, under the barrier's 0.66 m (fast engine, 20 s: 1 collision, spacing error 54°).
    out = run_qbotd(["sim", "encircle", "--fast", "--robots", "10", "--duration", "1", "--settle", "0.5"])
    assert out.returncode == 2, out.stdout + out.stderr
    assert "1.0 m is too small for 10 robots" in out.stderr
