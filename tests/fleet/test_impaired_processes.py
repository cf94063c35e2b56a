"""An impaired network between real daemon processes (``qbotd world`` + three ``qbotd run``, CURVE
sockets): 20 % loss with delay and jitter through the mesh node's test hook, and qbot3
partitioned for 15 s of world time.  During the partition qbot3 holds ("heard no peer") and the
others list it lost; after it heals the links carry states again by themselves, qbot3 rejoins
and runs its law again; nobody touches anybody."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from qbotd.sim.processes import FleetProcesses

pytestmark = pytest.mark.slow

SCENARIO = Path(__file__).with_name("data") / "ring3-moving.toml"
THREE = ["qbot1", "qbot2", "qbot3"]
CUT_S, HEAL_S = 22.0, 37.0  # 15 s (each `qbotd status` takes a second or more on a loaded machine)


def _status(fp: FleetProcesses, rid: str) -> dict[str, Any]:
    out = subprocess.run([sys.executable, "-m", "qbotd", "status", "--socket", str(fp.run_dir / f"{rid}.sock"), "--json"],
                         capture_output=True, text=True, timeout=30)
    return json.loads(out.stdout) if out.returncode == 0 else {}


def _alive(status: dict[str, Any], peer: str) -> bool:
    return any(p["id"] == peer and p["alive"] for p in status.get("peers", []))


def _until_world(fp: FleetProcesses, t_s: float, within_s: float = 60.0) -> None:
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        snap = fp.snapshot()
        if snap is not None and snap.world_t_s >= t_s:
            return
        time.sleep(0.2)
    raise AssertionError(f"world time {t_s} s not reached")


def test_partition_between_real_processes_holds_and_heals(tmp_path: Path) -> None:
    net = f"loss=0.2,delay_s=0.05,jitter_s=0.03;partition=qbot3@{CUT_S}:{HEAL_S};seed=1"
    fp = FleetProcesses(tmp_path / "run", scenario=str(SCENARIO), robot_env={"QBOTD_TEST_NET": net})
    try:
        fp.start()
        _until_world(fp, CUT_S - 4.0)
        before = {r: _status(fp, r) for r in THREE}
        assert all(_alive(before["qbot1"], p) for p in ("qbot2", "qbot3")), before["qbot1"].get("peers")

        _until_world(fp, CUT_S + 3.0)  # hold_after_silence_s (1.5 s) and the 1 s peer timeout passed
        during = {r: _status(fp, r) for r in ("qbot3", "qbot1", "qbot2")}
        assert during["qbot3"]["hold_reason"].startswith("heard no peer"), {r: (s.get("mode"), s.get("hold_reason"), [(p["id"], p["alive"], round(p["age_s"], 1)) for p in s.get("peers", [])]) for r, s in during.items()}
        assert not _alive(during["qbot1"], "qbot3") and not _alive(during["qbot2"], "qbot3")
        assert _alive(during["qbot1"], "qbot2")  # the rest of the fleet still talks (20 % loss)

        _until_world(fp, HEAL_S + 4.0)
        after = {r: _status(fp, r) for r in THREE}
        assert _alive(after["qbot1"], "qbot3") and _alive(after["qbot3"], "qbot1"), after["qbot3"].get("peers")
        assert not after["qbot3"]["hold_reason"].startswith("heard no peer")
        final = fp.snapshot()
        assert final is not None
        assert final.collisions.get("robot_robot", 0) == 0
    finally:
        codes = fp.close()
    assert all(codes[r] == 0 for r in THREE), codes
