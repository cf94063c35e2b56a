"""Accuracy on the fake world's synthetic Kinect frames, against exact ground truth.

Issue targets: detection ≥ 0.99 at 0.5–4 m, centroid error ≤ 1 px median, range error ≤ 2 %
median, under three light levels and with distractors (red and blue balls, a robot, a box and a
poster of the target's own colour).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from qbotd.core.camera import CameraIntrinsics
from qbotd.testing.vision import frame, make_pipeline
from qbotd.world import synthetic


@pytest.fixture(scope="module")
def results() -> list[tuple[synthetic.SyntheticFrame, object]]:
    pipe = make_pipeline()
    out = []
    for i, f in enumerate(synthetic.frames(CameraIntrinsics(), 60, seed=3)):
        out.append((f, pipe.process(frame(f.rgb, f.depth_mm, i)).target))
    return out


@pytest.mark.parametrize("level", synthetic.LIGHT_LEVELS)
def test_accuracy_per_light_level(results: list[tuple[synthetic.SyntheticFrame, object]], level: float) -> None:
    rows = [(f, t) for f, t in results if f.light_level == level]
    assert len(rows) == 20
    hits = [(f, t) for f, t in rows if t.detected and math.hypot(t.u_px - f.visible_u_px, t.v_px - f.visible_v_px) < 3]  # type: ignore[attr-defined]
    assert len(hits) / len(rows) >= 0.99
    errors = [math.hypot(t.u_px - f.visible_u_px, t.v_px - f.visible_v_px) for f, t in hits]  # type: ignore[attr-defined]
    assert float(np.median(errors)) <= 1.0
    ranged = [(f, t) for f, t in hits if math.isfinite(t.range_m)]  # type: ignore[attr-defined]
    assert len(ranged) >= 0.8 * len(hits)  # balls nearer than the Kinect's 0.5 m have no reading
    range_errors = [abs(t.range_m - f.truth.projection.range_m) / f.truth.projection.range_m for f, t in ranged]  # type: ignore[attr-defined,union-attr]
    assert float(np.median(range_errors)) <= 0.02


def test_ranges_cover_half_to_four_metres(results: list[tuple[synthetic.SyntheticFrame, object]]) -> None:
    ranges = [f.range_m for f, _ in results]
    assert min(ranges) < 0.8 and max(ranges) > 3.6


def test_bearing_sign_and_robot_frame_position(results: list[tuple[synthetic.SyntheticFrame, object]]) -> None:
    for f, t in results:
        if not t.detected or not math.isfinite(t.range_m) or abs(f.bearing_rad) < 0.05:  # type: ignore[attr-defined]
            continue
        # REP-103: a ball to the left has a positive bearing and a positive robot-frame y.
        assert math.copysign(1.0, t.bearing_rad) == math.copysign(1.0, f.bearing_rad)  # type: ignore[attr-defined]
        assert math.copysign(1.0, t.y_m) == math.copysign(1.0, f.bearing_rad)  # type: ignore[attr-defined]
        true_x = 0.10 + f.range_m * math.cos(f.bearing_rad)
        true_y = f.range_m * math.sin(f.bearing_rad)
        assert math.hypot(t.x_m - true_x, t.y_m - true_y) < 0.03 * f.range_m + 0.02  # type: ignore[attr-defined]


def test_processing_time_and_stamp_are_reported() -> None:
    f = next(synthetic.frames(CameraIntrinsics(), 1, seed=1))
    fr = frame(f.rgb, f.depth_mm, 5)
    t = make_pipeline().process(fr).target
    assert t.stamp_s == fr.stamp_s and t.processing_ms > 0.0
    assert 0.0 < t.confidence <= 1.0


def test_seed_largest_blob_method_picks_the_poster_where_scoring_does_not() -> None:
    """The seed's largest-blob rule loses to a bigger patch of the target's colour; scoring wins."""
    intr = CameraIntrinsics()
    scene = synthetic.target_scene(3.0, 0.2, 1.0, distractors=True)
    from qbotd.world.render import Renderer

    rgb, depth = Renderer(intr, seed=0).render(scene, synthetic.camera())
    fr = frame(rgb, depth)
    scored = make_pipeline().process(fr).target
    largest = make_pipeline(method="largest", min_confidence=0.0).process(fr).target
    assert scored.detected and abs(scored.range_m - 3.0) < 0.06
    assert largest.detected and scored.u_px < 320 and abs(largest.u_px - scored.u_px) > 50


@pytest.fixture(scope="module")
def still_sequence() -> list[synthetic.SyntheticFrame]:
    return list(synthetic.still_camera_frames(CameraIntrinsics(), 60))


def _on_target(pipe_method: str, frames: list[synthetic.SyntheticFrame]) -> tuple[float, int]:
    """(share of the frames with the target in view on which it is found within 3 px,
    detections while it is out of view), processing the sequence in order."""
    pipe = make_pipeline(method=pipe_method)
    hits = in_view = wrong = 0
    for i, f in enumerate(frames):
        t = pipe.process(frame(f.rgb, f.depth_mm, i)).target
        if f.visible_area_px == 0:
            wrong += t.detected
            continue
        in_view += 1
        hits += t.detected and math.hypot(t.u_px - f.visible_u_px, t.v_px - f.visible_v_px) < 3
    return hits / in_view, wrong


def test_a_still_camera_with_a_same_coloured_decoy_is_where_mog2_wins(still_sequence: list[synthetic.SyntheticFrame]) -> None:
    """A resting ball of the target's colour and size, nearer than the rolling target: colour and
    shape cannot tell them apart, so scored (and the seed's largest blob) take the decoy; the
    background model takes only what moves."""
    assert sum(f.visible_area_px > 0 for f in still_sequence) == 60
    mog2_rate, mog2_wrong = _on_target("mog2", still_sequence)
    scored_rate, scored_wrong = _on_target("scored", still_sequence)
    assert mog2_rate >= 0.8 and mog2_wrong == 0
    assert scored_rate <= 0.1 and scored_wrong == 30  # the decoy, on every frame before the target enters


def test_mog2_loses_where_the_scene_changes_every_frame(results: list[tuple[synthetic.SyntheticFrame, object]]) -> None:
    """On the mixed frames (a new scene each, as from a moving robot) everything is foreground."""
    frames = [f for f, _ in results]
    mog2_rate, _ = _on_target("mog2", frames)
    scored_rate, _ = _on_target("scored", frames)
    assert scored_rate >= 0.99 and mog2_rate <= 0.8
