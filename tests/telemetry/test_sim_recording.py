"""``qbotd sim --record``: one MCAP file of a simulated fleet, stamped in simulated seconds."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader

from qbotd.testing.cli import run_qbotd


@pytest.mark.slow
def test_sim_records_every_robot_and_the_truth_in_simulated_time(tmp_path: Path) -> None:
    out = tmp_path / "sim.mcap"
    result = run_qbotd(["sim", "encircle", "--duration", "6", "--settle", "3", "--record", str(out), "--json"], timeout=120)
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["telemetry"]["record"] == [str(out)]
    counts: Counter[str] = Counter()
    stamps: list[float] = []
    with out.open("rb") as fh:
        for _, channel, message in make_reader(fh).iter_messages():
            counts[channel.topic] += 1
            stamps.append(message.log_time / 1e9)
    for robot in ("qbot1", "qbot2", "qbot3"):
        assert counts[f"/{robot}/pose"] > 0 and counts[f"/{robot}/wheel_cmd"] > 0 and counts[f"/{robot}/mode"] >= 1
        assert counts[f"/world/{robot}_pose"] == counts["/world/target"]
    assert counts["/world/scene"] == 1
    # 10 Hz truth samples over 6 simulated seconds, however fast the machine ran it.
    assert 55 <= counts["/world/target"] <= 61
    assert 0.0 <= min(stamps) and max(stamps) <= 6.2


def test_sim_record_refuses_the_fast_engine(tmp_path: Path) -> None:
    result = run_qbotd(["sim", "encircle", "--fast", "--record", str(tmp_path / "x.mcap")])
    assert result.returncode == 2
    assert "record one run of the daemon engine" in result.stderr
    assert not (tmp_path / "x.mcap").exists()
