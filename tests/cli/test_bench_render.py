"""``qbotd bench render`` runs as a real subprocess and reports what it promises."""

from __future__ import annotations

import json

from qbotd.testing.cli import run_qbotd


def test_bench_render_json() -> None:
    result = run_qbotd(["bench", "render", "--frames", "5", "--json", "--vision-errors"])
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["frames"] == 5
    assert 0 < report["median_ms"] <= report["p99_ms"]
    assert report["sensor_observe_median_us"] > 0 and report["sensor_obstacles_median_us"] > 0
    assert report["machine"]["nproc"] >= 1 and report["machine"]["cpu"]
    assert (report["width_px"], report["height_px"]) == (640, 480)
    rows = report["vision_errors"]
    assert [r["distance_m"] for r in rows] == [0.8, 1.5, 2.5, 3.5]
    for r in rows:
        # vision finds the ball in every frame and both error columns are of the same order
        assert r["frames"] == 12
        assert 0 < r["vision_range_mm"] < 20 and 0 < r["model_range_mm"] < 20
        assert r["vision_u_px"] < 0.5 and r["model_u_px"] < 0.5


def test_bench_render_text_and_bad_arguments() -> None:
    result = run_qbotd(["bench", "render", "--frames", "3", "--tilt-deg", "10", "--noise", "ideal"])
    assert result.returncode == 0 and "median" in result.stdout and "tilt 10 deg" in result.stdout
    bad = run_qbotd(["bench", "render", "--frames", "0"])
    assert bad.returncode == 2 and "--frames must be >= 1" in bad.stderr and "Traceback" not in bad.stderr
    bad = run_qbotd(["bench", "render", "--noise", "loud"])
    assert bad.returncode == 2 and "invalid choice" in bad.stderr
