"""Evidence blobs: peaks of the learned colour evidence's centre-surround contrast as proposals
of the full-resolution fallback, for small blurred balls whose pixels barely reach the colour
threshold (``[vision] evidence_blobs``, threshold learned at calibration).

Scenes are the drawn field scenes of ``test_context`` (exact geometry, seeded noise).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from qbotd.perception import blobs
from qbotd.perception.calibration import learn_from_labels, load_calibration, save_calibration
from qbotd.testing.vision import BALL_RGB as BALL_RGB_NOISELESS
from qbotd.testing.vision import calibration, frame, make_pipeline, scene

SMALL_BALL = (330, 380, 3)


def blurred_small_ball(seed: int = 11, sigma_px: float = 1.6) -> npt.NDArray[np.uint8]:
    """The field with one 3 px ball blurred (σ 1.6 px: motion and focus) into it."""
    import cv2

    img = scene([], seed=seed)
    ball = cv2.GaussianBlur(scene([SMALL_BALL], seed=seed), (0, 0), sigma_px)
    u, v, _ = SMALL_BALL
    img[v - 20 : v + 20, u - 20 : u + 20] = ball[v - 20 : v + 20, u - 20 : u + 20]
    return img


def test_a_blurred_small_ball_is_found_only_by_its_evidence_peak() -> None:
    cal = calibration()
    assert cal.evidence_min_contrast >= 1.0
    found = {}
    for on in (False, True):
        pipe = make_pipeline(evidence_blobs=on)
        pipe.apply_calibration(cal)
        found[on] = pipe.process(frame(blurred_small_ball())).target
    assert not found[False].detected  # its few strong pixels stay below the minimum area
    t = found[True]
    assert t.detected
    assert abs(t.u_px - SMALL_BALL[0]) <= 1.0 and abs(t.v_px - SMALL_BALL[1]) <= 1.0


def test_no_evidence_target_on_an_empty_field_or_without_a_learned_threshold() -> None:
    import msgspec

    cal = calibration()
    pipe = make_pipeline(evidence_blobs=True)
    pipe.apply_calibration(cal)
    for seed in range(20, 25):
        assert not pipe.process(frame(scene([], seed=seed))).target.detected
    # A calibration without the learned threshold (older files) proposes no evidence blobs.
    pipe.apply_calibration(msgspec.structs.replace(cal, evidence_min_contrast=0.0))
    assert not pipe.process(frame(blurred_small_ball())).target.detected


def test_the_threshold_is_the_strongest_off_ball_peak_of_the_calibration_frames() -> None:
    """A ball-coloured speck on the field away from the labelled ball in every calibration frame
    raises the threshold above that speck's contrast, so such specks are not proposed later."""
    import cv2

    samples = []
    for i, (u, v, r) in enumerate([(200, 300, 14), (420, 330, 12), (320, 260, 10), (120, 400, 16), (520, 280, 11)]):
        img = scene([(u, v, r)], seed=i)
        speck = cv2.GaussianBlur(scene([(560, 420, 3)], seed=i), (0, 0), 1.6)
        img[400:440, 540:580] = speck[400:440, 540:580]
        samples.append((img, (float(u), float(v), 2.0 * r + 1, 2.0 * r + 1)))
    cal = learn_from_labels(samples, source="test")
    pipe = make_pipeline()
    pipe.apply_calibration(cal)
    scores = pipe.color_evidence(samples[0][0])
    assert scores is not None
    contrast = blobs.evidence_contrast(scores)
    speck_peak = max(v for x, y, v in blobs.evidence_peaks(contrast, 0.0, 50) if abs(x - 560) <= 3 and abs(y - 420) <= 3)
    assert cal.evidence_min_contrast > calibration().evidence_min_contrast
    assert cal.evidence_min_contrast >= speck_peak - 0.5  # scored by a table without that frame
    assert not any(abs(c.u_px - 560) <= 3 for c, _ in blobs.evidence_candidates(contrast, cal.evidence_min_contrast))


def test_evidence_candidates_are_round_blobs_at_the_peak() -> None:
    cal = calibration()
    pipe = make_pipeline()
    pipe.apply_calibration(cal)
    scores = pipe.color_evidence(blurred_small_ball())
    assert scores is not None
    found = blobs.evidence_candidates(blobs.evidence_contrast(scores), cal.evidence_min_contrast)
    assert found
    c, value = found[0]
    assert value >= cal.evidence_min_contrast
    assert abs(c.u_px - SMALL_BALL[0]) <= 1.0 and abs(c.v_px - SMALL_BALL[1]) <= 1.0
    assert c.aspect >= blobs.EVIDENCE_MIN_ASPECT and c.component is not None
    assert c.component.shape == (c.bbox[3], c.bbox[2])
    assert make_pipeline().color_evidence(blurred_small_ball()) is None  # box models: no evidence


def test_field_coloured_evidence_blobs_are_field_not_a_ball_on_it() -> None:
    """With a field rule an evidence blob whose own pixels are mostly field colour is dropped
    (and does not raise the learned threshold); the blurred small ball's blob is not."""
    from qbotd.perception.blobs import Candidate
    from qbotd.perception.calibration import field_coloured

    cal = calibration()
    assert cal.field_min_fraction > 0.0
    lo, hi = cal.field_hsv_lower, cal.field_hsv_upper
    img = blurred_small_ball()
    pipe = make_pipeline()
    pipe.apply_calibration(cal)
    scores = pipe.color_evidence(img)
    assert scores is not None
    ball, _ = blobs.evidence_candidates(blobs.evidence_contrast(scores), cal.evidence_min_contrast)[0]
    assert not field_coloured(img, ball, lo, hi)
    # The same blob shape on plain field, and one that is half ball, half field.
    comp = np.full((7, 7), 255, np.uint8)
    on_field = Candidate(100.5, 400.5, 49.0, (97, 397, 7, 7), component=comp)
    assert field_coloured(img, on_field, lo, hi)
    half = img.copy()
    half[397:404, 97:101] = BALL_RGB_NOISELESS
    assert not field_coloured(half, on_field, lo, hi)  # 4 of 7 columns are ball colour
    assert not field_coloured(img, Candidate(100.5, 400.5, 49.0, (97, 397, 7, 7)), lo, hi)  # no pixels: no verdict


def test_the_threshold_survives_the_calibration_file(tmp_path: object) -> None:
    from pathlib import Path

    path = Path(str(tmp_path)) / "cal.toml"
    cal = calibration()
    save_calibration(cal, path)
    assert load_calibration(path).evidence_min_contrast == cal.evidence_min_contrast


def test_grow_levels_read_off_the_evidence_equal_the_colour_look_up() -> None:
    """The fallback reads its grow levels off the evidence image it already has; they must be
    exactly the levels of the model's own grow table."""
    import msgspec

    from qbotd.perception.calibration import _threshold
    from qbotd.perception.color import ColorModel

    img = blurred_small_ball()
    cal = calibration()
    seen: set[int] = set()
    # The learned thresholds, ratio 15 without a weak level (the ball's rim is then weak: level
    # 128), others, and a strong threshold below the evidence floor (levels the floored evidence
    # cannot tell apart: the colour look-up must be used).
    pairs = ((cal.lut_threshold, cal.lut_weak_threshold), (_threshold(15.0), 0), (150, 100), (60, 0))
    for strong_at, weak_at in pairs:
        model = ColorModel(msgspec.structs.replace(cal, lut_threshold=strong_at, lut_weak_threshold=weak_at))
        evidence = model.evidence(img)
        assert evidence is not None
        direct, weak = model.grow_levels(img)
        read_off, weak_too = model.grow_levels(img, evidence)
        assert weak and weak_too and np.array_equal(direct, read_off)
        seen |= set(np.unique(direct).tolist())
    assert seen == {0, 128, 255}
