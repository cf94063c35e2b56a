"""Fleet-wide stop and resume between real processes: ``qbotd world`` + three ``qbotd run`` on the
CURVE mesh.  The operator reaches one robot only; the other two hear the stop relayed robot to
robot, report who stopped them and through whom, and their bases stand still (world ground
truth).  A robot's own key can command nothing; a mode request during the stop is refused;
``qbotd fleet resume`` brings every robot back."""

from __future__ import annotations

import asyncio
import json
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from qbotd.config.fleet import load_fleet_config
from qbotd.mesh.keys import resolve_keys_dir
from qbotd.mesh.node import MeshNode
from qbotd.sim.processes import FleetProcesses

pytestmark = pytest.mark.slow

SCENARIO = Path(__file__).with_name("data") / "ring3-moving.toml"
THREE = ["qbot1", "qbot2", "qbot3"]


def _qbotd(*args: str, timeout: float = 30.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "qbotd", *args], capture_output=True, text=True, timeout=timeout)


def _status(fp: FleetProcesses, rid: str) -> dict[str, Any]:
    out = _qbotd("status", "--socket", str(fp.run_dir / f"{rid}.sock"), "--json")
    return json.loads(out.stdout) if out.returncode == 0 else {}


def _wait_for(what: str, check: Any, within_s: float) -> Any:
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        value = check()
        if value:
            return value
        time.sleep(0.3)
    raise AssertionError(f"not within {within_s} s: {what}")


def test_fleet_stop_relayed_latched_and_resumed(tmp_path: Path) -> None:
    fp = FleetProcesses(tmp_path / "run", scenario=str(SCENARIO))
    try:
        fp.start()
        _wait_for("all three encircling", lambda: all(_status(fp, r).get("mode") == "encircle" for r in THREE), 60.0)

        # A robot's own key commands nothing (only a relayed stop).
        fleet = load_fleet_config(fp.fleet_path)

        async def as_robot() -> Any:
            node = MeshNode("qbot3", fleet, keys_dir=resolve_keys_dir(fp.fleet_path, fleet), listen_only=True)
            await node.start()
            try:
                return await node.send_command("qbot1", "set_mode", "detection", timeout_s=5.0)
            finally:
                await node.stop()

        refused = asyncio.run(as_robot())
        assert refused is not None and not refused.ok and "operator key" in refused.detail

        # The operator reaches qbot1 only; qbot1 relays.
        out = _qbotd("fleet", "stop", "--fleet", str(fp.fleet_path), "--only", "qbot1", "--json")
        assert out.returncode == 0, out.stdout + out.stderr
        reply = json.loads(out.stdout)
        assert reply["all_acked"] and reply["robots"][0]["robot"] == "qbot1"

        def stopped() -> dict[str, dict[str, Any]] | None:
            st = {r: _status(fp, r) for r in THREE}
            return st if all(s.get("mode") == "stopped" and s.get("fleet_stop") for s in st.values()) else None

        st = _wait_for("every robot stopped", stopped, 10.0)
        assert st["qbot1"]["fleet_stop"]["by"] == "operator" and st["qbot1"]["fleet_stop"]["via"] == ""
        for rid in ("qbot2", "qbot3"):
            assert st[rid]["fleet_stop"]["by"] == "operator"
            assert st[rid]["fleet_stop"]["via"] in THREE  # relayed by a peer
            assert st[rid]["fleet_stop"]["token"] == reply["token"]

        # The bases stand still (ground truth, world time).
        time.sleep(1.5)
        a = fp.snapshot()
        time.sleep(1.0)
        b = fp.snapshot()
        assert a is not None and b is not None and b.world_t_s > a.world_t_s + 0.5
        for rid in THREE:
            assert math.dist(a.poses[rid][:2], b.poses[rid][:2]) < 0.01, rid

        # A stop outranks every mode: an operator's set_mode is refused until resume.
        out = _qbotd("fleet", "mode", "qbot2", "encircle", "--fleet", str(fp.fleet_path), "--json")
        assert out.returncode == 1 and "fleet stop" in json.loads(out.stdout)["detail"], out.stdout + out.stderr

        out = _qbotd("fleet", "resume", "--fleet", str(fp.fleet_path), "--json")
        assert out.returncode == 0, out.stdout + out.stderr
        assert {r["robot"] for r in json.loads(out.stdout)["robots"] if r["ok"]} == set(THREE)
        _wait_for("all three encircling again",
                  lambda: all(_status(fp, r).get("mode") == "encircle" and not _status(fp, r).get("fleet_stop")
                              for r in THREE), 30.0)
    finally:
        codes = fp.close()
    assert all(codes[r] == 0 for r in THREE), codes
