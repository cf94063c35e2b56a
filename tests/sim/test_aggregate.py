"""`qbotd sim --runs K` aggregates: worst cases, means and how many runs meet issue 6's targets."""

from __future__ import annotations

from typing import Any

from qbotd.cli.sim import _aggregate


def _run(seed: int, radius: float, spacing: float, estimate: float, collisions: int = 0) -> dict[str, Any]:
    return {
        "seed": seed, "behavior": "encircle", "robots": 3, "duration_s": 32.0, "settle_s": 20.0,
        "collisions": collisions, "min_separation_m": 1.0, "min_target_distance_m": 0.5,
        "radius_error_rms_m": radius, "spacing_error_max_deg": spacing,
        "target_estimate_error_rms_m": estimate, "realtime_factor": 30.0,
    }


def test_counts_runs_within_every_target_and_averages() -> None:
    out = _aggregate([
        _run(0, 0.03, 4.0, 0.02),                  # within
        _run(1, 0.03, 5.5, 0.02),                  # spacing over 5°
        _run(2, 0.06, 3.0, 0.02),                  # radius over 0.05 m
        _run(3, 0.03, 3.0, 0.02, collisions=1),    # a contact
        _run(4, 0.04, 2.0, float("nan")),          # no estimate: not within
    ])
    assert out["runs_within_encircle_targets"] == 1
    assert out["runs_with_collisions"] == 1
    assert out["radius_error_rms_m"] == 0.06  # the worst run
    assert abs(out["radius_error_rms_m_mean"] - 0.038) < 1e-12
    assert abs(out["spacing_error_max_deg_mean"] - 3.5) < 1e-12
