"""``qbotd bench faults --json``: the fault suite runs for real and reports the issue's shape."""

from __future__ import annotations

import json

import pytest

from qbotd.testing.cli import run_qbotd


@pytest.mark.slow
def test_the_fault_suite_reports_each_attack_with_its_stop_time() -> None:
    proc = run_qbotd(["bench", "faults", "--json", "--only", "serial_bad_checksums", "--only", "config_unbounded_timing"],
                     timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads(proc.stdout)
    by_name = {a["name"]: a for a in report["attacks"]}
    assert set(by_name) == {"serial_bad_checksums", "config_unbounded_timing"}
    for entry in report["attacks"]:
        assert {"name", "wheels_zero_s", "ok", "detail"} <= set(entry)
        assert entry["ok"] is True
    assert isinstance(by_name["serial_bad_checksums"]["wheels_zero_s"], float)  # the base read a zero command
    assert by_name["config_unbounded_timing"]["wheels_zero_s"] is None and by_name["config_unbounded_timing"]["keeps_going"]


def test_an_unknown_attack_is_a_usage_error() -> None:
    proc = run_qbotd(["bench", "faults", "--only", "nope"])
    assert proc.returncode == 2 and "unknown attack" in proc.stderr and "serial_noise" in proc.stderr


def test_attacks_are_a_registry_another_fault_can_join() -> None:
    from qbotd.cli.bench import faults

    @faults.attack("test_only_attack", "15")
    def _extra(ctx: faults.BenchContext) -> faults.AttackResult:
        return faults.AttackResult("test_only_attack", 0.01, True, "registered")

    try:
        assert faults.ATTACKS["test_only_attack"].run is _extra
        with pytest.raises(ValueError, match="registered twice"):
            faults.attack("test_only_attack", "15")(_extra)
    finally:
        del faults.ATTACKS["test_only_attack"]
