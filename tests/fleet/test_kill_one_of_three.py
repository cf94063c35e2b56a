"""Kill one of three real daemon processes on loopback: the two left re-space to 180° within
10 s; restart it: it rejoins and the three re-space to 120° within 10 s.

Four OS processes — ``qbotd world`` and three ``qbotd run --driver fake --fleet …`` with the CURVE
mesh — and ground truth from the world server.  The robots start near the ring so the test does
not spend its time on the approach.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from qbotd.sim.processes import FleetProcesses, Snapshot

pytestmark = pytest.mark.slow

SCENARIO = """
name = "ring"
[room]
min_x_m = -3.0
min_y_m = -3.0
max_x_m = 3.0
max_y_m = 3.0
[[robots]]
name = "qbot1"
x_m = 1.1
y_m = 0.0
theta_deg = 180.0
[[robots]]
name = "qbot2"
x_m = -0.55
y_m = 0.95
theta_deg = -60.0
[[robots]]
name = "qbot3"
x_m = -0.5
y_m = -0.9
theta_deg = 60.0
[target]
motion = { kind = "static", x_m = 0.0, y_m = 0.0 }
"""


def _wait(fp: FleetProcesses, robots: list[str], tolerance_deg: float, within_s: float) -> Snapshot:
    """Poll the world until the live robots' spacing error is below tolerance (world time)."""
    first = fp.snapshot()
    assert first is not None
    deadline_world = first.world_t_s + within_s
    last = first
    while True:
        snap = fp.snapshot()
        if snap is not None:
            last = snap
            spacing, radius, sep = snap.ring(robots)
            if spacing < tolerance_deg and abs(radius - 1.0) < 0.15:
                return snap
            if snap.world_t_s > deadline_world:
                break
        for rid in robots:
            assert fp.alive(rid), f"{rid} exited; see {fp.run_dir / (rid + '.log')}"
        time.sleep(0.25)
    raise AssertionError(f"spacing of {robots} still {last.ring(robots)} at world t={last.world_t_s:.1f} s")


def test_kill_one_of_three_and_restart(tmp_path: Path) -> None:
    scenario = tmp_path / "ring.toml"
    scenario.write_text(SCENARIO)
    fp = FleetProcesses(tmp_path / "run", scenario=str(scenario))
    try:
        fp.start()
        three = ["qbot1", "qbot2", "qbot3"]
        _wait(fp, three, 8.0, 40.0)  # startup (vision, mesh, encircle) and settling
        fp.kill("qbot3", signal.SIGKILL)
        assert not fp.alive("qbot3")
        t_kill = fp.snapshot()
        _wait(fp, ["qbot1", "qbot2"], 10.0, 10.0)  # 180° within 10 s
        fp.start_robot("qbot3")
        _wait(fp, three, 10.0, 10.0 + 8.0)  # 8 s for the process to start, then 10 s
        final = fp.snapshot()
        assert final is not None and t_kill is not None
        assert final.collisions.get("robot_robot", 0) == 0
        assert final.collisions.get("robot_target", 0) == 0
        for _ in range(5):  # the operator's view agrees (the restarted robot may still be switching)
            status = fp.fleet_status()
            peers = status.get("peers", [])
            if {p["id"] for p in peers if p["alive"] and p["mode"] == "encircle"} == set(three):
                break
        else:
            raise AssertionError(f"qbotd fleet status: {status}")
        # A directed message to one robot, twice (a second CLI process must not look like a replay).
        for mode in ("stopped", "encircle"):
            out = subprocess.run(
                [sys.executable, "-m", "qbotd", "fleet", "mode", "qbot2", mode, "--fleet", str(fp.fleet_path), "--json"],
                capture_output=True, text=True, timeout=30,
            )
            assert out.returncode == 0 and json.loads(out.stdout)["ok"], out.stdout + out.stderr
    finally:
        codes = fp.close()
    assert codes["qbot1"] == 0 and codes["qbot2"] == 0 and codes["world"] == 0
