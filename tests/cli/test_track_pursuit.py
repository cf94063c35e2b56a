"""``qbotd track`` and ``qbotd pursuit`` as real subprocesses: JSON, plots, clear errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from qbotd.testing.cli import run_qbotd


def test_track_json_reports_every_metric() -> None:
    result = run_qbotd(["track", "--trajectory", "figure8", "--controller", "dfl", "--duration", "30", "--reference", "--no-accel-limits", "--json"])
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    for key in ("rms_error_m", "rms_window_s", "max_error_m", "final_error_m", "convergence_time_s", "saturated_fraction", "max_speed_mps", "feasible"):
        assert key in report
    assert report["rms_error_m"] < 1e-3 and report["reference_max_deviation_m"] < 5e-3
    assert report["start"] == {"x_m": 1.5, "y_m": 1.5, "theta_rad": pytest.approx(1.5707963267948966)}


def test_track_plot_writes_seed_style_figures(tmp_path: Path) -> None:
    out = tmp_path / "fig" / "circle.png"
    result = run_qbotd(["track", "--chamber-radius", "2.5", "--duration", "20", "--plot", str(out)])
    assert result.returncode == 0, result.stderr
    for path in (out, out.with_name("circle-speeds.png")):
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000
    assert "wall clearance" in result.stdout


def test_track_reports_an_infeasible_reference() -> None:
    result = run_qbotd(["track", "--radius", "2", "--duration", "10", "--json"])
    report = json.loads(result.stdout)
    assert result.returncode == 0 and report["feasible"] is False and "wheel" in report["feasibility"]["reason"]


@pytest.mark.parametrize(
    ("args", "word"),
    [
        (["--radius", "-1"], "radius"),
        (["--rate", "0"], "rate"),
        (["--zeta", "1.5"], "zeta"),
        (["--a", "0"], "a must be"),
        (["--gamma", "0"], "gamma"),
    ],
)
def test_track_rejects_infeasible_parameters(args: list[str], word: str) -> None:
    result = run_qbotd(["track", *args])
    assert result.returncode == 2 and word in result.stderr and "Traceback" not in result.stderr
    assert result.stderr.count("\n") == 1


def test_pursuit_json_summary() -> None:
    result = run_qbotd(["pursuit", "--runs", "3", "--duration", "12", "--max-linear", "0.7", "--reverse", "0.5", "--json"])
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["runs"] == 3 and 0.0 <= summary["success_rate"] <= 1.0
    assert summary["sensor"]["model"] == "qbotd.world.sensor.GeometricSensor"
    assert set(summary["by_motion"]) == {"straight", "circle", "random"}


def test_pursuit_rejects_bad_values() -> None:
    result = run_qbotd(["pursuit", "--runs", "0"])
    assert result.returncode == 2 and "runs" in result.stderr
    result = run_qbotd(["pursuit", "--runs", "1", "--reverse", "2"])
    assert result.returncode == 2 and "pursuit_max_reverse_mps" in result.stderr


@pytest.mark.parametrize("command", [["track", "--duration", "2", "--plot"], ["demo", "--duration", "2", "--settle", "1", "--out"]])
def test_an_unwritable_output_path_is_one_line(tmp_path: Path, command: list[str]) -> None:
    (tmp_path / "file").write_text("a file where a directory should be")
    target = tmp_path / "file" / ("out.png" if command[0] == "track" else "demo-out")
    result = run_qbotd([*command, str(target)])
    assert result.returncode == 1, result.stderr
    assert result.stderr.startswith(f"qbotd: error: {target}: cannot ") and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
