"""Self-training: confirmed detections mixed into the learned colour model (``[vision]
self_training``).  Drawn field scenes of ``test_context`` (exact geometry, seeded noise)."""

from __future__ import annotations

from pathlib import Path

import msgspec
import numpy as np
import numpy.typing as npt
import pytest

from qbotd.core.errors import ConfigError
from qbotd.perception.blobs import Candidate
from qbotd.perception.calibration import ColorCalibration, load_calibration, save_calibration
from qbotd.perception.selftrain import FOLD_INTERVAL_S, SelfTraining
from qbotd.testing.vision import calibration as learned_calibration
from qbotd.testing.vision import frame, make_pipeline, scene


def calibration() -> ColorCalibration:
    """test_context's five-frame calibration with its threshold pinned at ratio 15, no weak
    level — these tests are about self-training, not the threshold choice.  (On these clean
    frames every option of the grid ties; the plateau's centre, ratio 60 with a weak level at
    30, leaves a ball dimmed to 80 % to the full-resolution fallback, whose detections are not
    folded.)"""
    from qbotd.perception.calibration import _threshold

    return msgspec.structs.replace(learned_calibration(), lut_threshold=_threshold(15.0), lut_weak_threshold=0)


def dimmed(img: npt.NDArray[np.uint8], ball: tuple[int, int, int], factor: float) -> npt.NDArray[np.uint8]:
    """``img`` with the ball's disc darkened by ``factor`` (the light over it dims)."""
    import cv2

    out = img.copy()
    disc = np.zeros(img.shape[:2], np.uint8)
    cv2.circle(disc, ball[:2], ball[2], 1, -1)
    out[disc > 0] = np.clip(out[disc > 0].astype(np.float64) * factor, 0, 255).astype(np.uint8)
    return out


def confident(u: float, v: float, r: float) -> Candidate:
    return Candidate(u, v, np.pi * r * r, (int(u - r), int(v - r), int(2 * r), int(2 * r)), confidence=0.9)


def test_a_learned_calibration_keeps_its_histograms_through_the_file(tmp_path: Path) -> None:
    cal = calibration()
    assert cal.target_counts and cal.background_counts
    assert SelfTraining(cal, 0.15).active
    path = tmp_path / "cal.toml"
    save_calibration(cal, path)
    loaded = load_calibration(path)
    assert (loaded.target_counts, loaded.background_counts) == (cal.target_counts, cal.background_counts)
    # Older files and box models have none: nothing to self-train.
    assert not SelfTraining(msgspec.structs.replace(cal, target_counts="", background_counts=""), 0.15).active
    assert not SelfTraining(ColorCalibration(), 0.15).active
    text = path.read_text(encoding="utf-8").replace(cal.target_counts, "bm90IHpsaWI=")
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError, match="target_counts"):
        load_calibration(path)


def test_only_confirmed_detections_are_folded_and_at_most_one_per_second() -> None:
    cal = calibration()
    st = SelfTraining(cal, 0.15)
    img = scene([(300, 320, 14)], seed=90)
    assert st.fold(img, replace_conf(confident(300, 320, 14), 0.2), 0.0) is None  # not sure enough
    assert st.fold(img, confident(300, 320, 4), 0.0) is None  # too small: mostly blurred rim
    cut = Candidate(3.0, 320.0, 300.0, (0, 306, 14, 28), confidence=0.9, at_border=True)
    assert st.fold(img, cut, 0.0) is None  # cut by the border
    assert st.fold(img, confident(300, 320, 14), 0.0) is not None
    assert st.fold(img, confident(300, 320, 14), 0.5 * FOLD_INTERVAL_S) is None  # too soon
    assert st.fold(img, confident(300, 320, 14), FOLD_INTERVAL_S) is not None
    assert st.folds == 2


def replace_conf(c: Candidate, confidence: float) -> Candidate:
    from dataclasses import replace

    return replace(c, confidence=confidence)


def test_folding_a_dimmer_ball_raises_its_colour_evidence_within_the_weight() -> None:
    cal = calibration()
    ball = (300, 320, 14)
    dim = dimmed(scene([ball], seed=91), ball, 0.6)
    before = make_pipeline(self_training=False)
    before.apply_calibration(cal)
    scores_before = before.color_evidence(dim)
    st = SelfTraining(cal, 0.15)
    adapted = cal
    for i in range(20):
        folded = st.fold(dimmed(scene([ball], seed=100 + i), ball, 0.6), confident(*ball), float(i))
        assert folded is not None
        adapted = folded
    after = make_pipeline(self_training=False)
    after.apply_calibration(adapted)
    scores_after = after.color_evidence(dim)
    assert scores_before is not None and scores_after is not None
    disc = np.zeros(dim.shape[:2], bool)
    disc[ball[1] - 5 : ball[1] + 5, ball[0] - 5 : ball[0] + 5] = True
    assert float(scores_after[disc].mean()) > float(scores_before[disc].mean()) + 16  # > 1 octave
    # The calibration's own ball colour is still ball colour: the online share is bounded.
    bright = scene([ball], seed=92)
    t = after.process(frame(bright)).target
    assert t.detected and abs(t.u_px - ball[0]) < 2
    # Thresholds and rules are the calibration's.
    assert (adapted.lut_threshold, adapted.field_min_fraction) == (cal.lut_threshold, cal.field_min_fraction)


def test_the_pipeline_self_trains_on_confident_frames_and_forgets_on_recalibration() -> None:
    cal = calibration()
    ball = (300, 320, 14)
    # The ball a little dimmer than in calibration; stamps 0, 1, 2, 3 s.
    frames = [frame(dimmed(scene([ball], seed=110 + i), ball, 0.8), seq=i) for i in range(4)]
    on, off = make_pipeline(), make_pipeline(self_training=False)
    for pipe in (on, off):
        pipe.apply_calibration(cal)
        for f in frames:
            assert pipe.process(f).target.detected
    assert off.calibration.lut == cal.lut  # switched off: the model never changes
    assert on.calibration.lut != cal.lut  # on: the model moved
    assert on.calibration.lut_threshold == cal.lut_threshold
    on.apply_calibration(cal)  # a (re)calibration starts from the calibration again
    assert on.calibration.lut == cal.lut
    # A small ball is detected but not folded (its pixels are mostly rim).
    small = make_pipeline()
    small.apply_calibration(cal)
    for i in range(3):
        assert small.process(frame(scene([(300, 320, 4)], seed=130 + i), seq=i)).target.detected
    assert small.calibration.lut == cal.lut


def test_the_fold_waits_for_maintain_or_the_next_frame() -> None:
    """The ~5 ms table rebuild is not part of the frame that triggered it: the daemon's vision
    task calls ``maintain()`` once the perception is out; without it the next frame does it
    first, so the model each frame sees is the same either way."""
    cal = calibration()
    ball = (300, 320, 14)
    frames = [frame(dimmed(scene([ball], seed=140 + i), ball, 0.8), seq=i) for i in range(2)]
    maintained, lazy = make_pipeline(), make_pipeline()
    for pipe in (maintained, lazy):
        pipe.apply_calibration(cal)
        assert pipe.process(frames[0]).target.detected
        assert pipe.calibration.lut == cal.lut  # folded later, not inside this frame
    assert maintained.maintain() and not maintained.maintain()  # once
    assert maintained.calibration.lut != cal.lut
    lazy.process(frames[1])  # did the pending fold first
    assert lazy.calibration.lut == maintained.calibration.lut
    assert not make_pipeline().maintain()  # nothing pending
