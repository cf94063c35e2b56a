"""``qbotd bench serial`` runs end to end (numbers are not asserted: benchmarks measure, tests check)."""

from __future__ import annotations

import json
from typing import Any


def test_bench_serial_reports_every_field(qbotd_cli: Any) -> None:
    proc = qbotd_cli(["bench", "serial", "--json", "--packets", "300", "--commands", "40", "--rate", "200"])
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["packets"] == 300 and result["packet_bytes"] == 81
    assert set(result["throughput_pps"]) == {"framing", "decode", "full"}
    assert all(v > 0 for v in result["throughput_pps"].values())
    assert result["commands_lost"] == 0  # every tick's command reached the pty base
    assert 0 < result["latency_median_ms"] <= result["latency_p99_ms"] <= result["latency_max_ms"]


def test_bench_serial_rejects_bad_arguments(qbotd_cli: Any) -> None:
    proc = qbotd_cli(["bench", "serial", "--packets", "5"])
    assert proc.returncode != 0
    assert "--packets" in proc.stderr and "Traceback" not in proc.stderr
