"""Real OpenCV on real images: the RoboCup MSL ball set and the TUM/Kinect office frame.

The RoboCup thresholds are what the pipeline reaches (see docs/vision.md) minus a small margin,
or the issue's target itself where that is the stricter bound.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from qbotd.core.camera import CameraIntrinsics, CameraMount
from qbotd.core.robot import RgbdFrame
from qbotd.perception.evaluation import Label, evaluate, read_labels, sample_calibration, split_calibration
from qbotd.perception.frames import read_depth_mm, read_rgb
from qbotd.perception.pipeline import Detection, VisionPipeline
from qbotd.perception.settings import VisionSettings
from qbotd.testing.checkout import KINECT, ROBOCUP, needs_data

pytestmark = needs_data


@pytest.fixture(scope="module")
def robocup_result() -> dict[str, object]:
    labels = read_labels(ROBOCUP / "ball_boxes_pixels.csv")
    return evaluate(ROBOCUP, labels, VisionSettings(method="scored"), calibrate_first=5)


def test_calibration_protocol_is_first_five_with_a_ball() -> None:
    labels = read_labels(ROBOCUP / "ball_boxes_pixels.csv")
    calib, rest = split_calibration(labels, 5)
    assert sorted(calib) == ["20190606/r2", "20230709/r5"]
    for chosen in calib.values():
        assert len(chosen) == 5 and all(lab.box is not None for lab in chosen)
    assert len(rest) == len(labels) - 10
    assert not {lab.image for lab in rest} & {lab.image for c in calib.values() for lab in c}


@pytest.mark.slow
def test_robocup_dark_subset_meets_targets(robocup_result: dict[str, object]) -> None:
    dark = robocup_result["subsets"]["20230709/r5"]  # type: ignore[index]
    assert dark["images"] == 70
    assert dark["detection_rate"] >= 0.97  # reached 1.000 (70 of 70; 69 between the grid-aware rectangle rule and the tie rule, 67 before the ceiling rule)
    assert dark["false_detection_rate"] <= 0.02  # reached 0 of 70 (1 between the grid-aware rectangle rule and the tie rule, 3 before the ceiling rule)
    assert dark["centroid_error_px_median"] <= 2.8  # reached 2.33 px


@pytest.mark.slow
def test_robocup_bright_subset_and_overall(robocup_result: dict[str, object]) -> None:
    bright = robocup_result["subsets"]["20190606/r2"]  # type: ignore[index]
    assert bright["images"] == 43 and bright["with_target"] == 37
    assert bright["detection_rate"] >= 0.78  # reached 0.811 (30 of 37; 0.757 before field-coloured peaks were dropped)
    assert bright["false_detection_rate"] <= 0.03  # reached 0 of 43
    assert bright["centroid_error_px_median"] <= 2.4  # reached 2.18 px (1.71 without self-training)
    # Over both: the three targets are met (detection reached 0.925, 99 of 107, false
    # 1 of 113; the random-split medians are in docs/vision.md).
    assert robocup_result["detection_rate"] >= 0.92  # type: ignore[operator]  # reached 0.935
    assert robocup_result["false_detection_rate"] <= 0.02  # type: ignore[operator]  # reached 0.000
    assert robocup_result["centroid_error_px_median"] <= 3.0  # type: ignore[operator]


@pytest.mark.slow
def test_glare_rule_turns_false_detections_beside_the_lamps_into_hits() -> None:
    """Bright venue, random split seed 9: no calibration ball has clipped white around it, so the
    glare rule is learned; in two cam3 frames the detection beside the hall's glare was false
    without it, and with it the ball wins."""
    import msgspec

    from qbotd.perception.calibration import learn_from_labels
    from qbotd.perception.evaluation import image_intrinsics, in_box

    labels = read_labels(ROBOCUP / "ball_boxes_pixels.csv")
    calib, rest = sample_calibration(labels, 5, 9)
    cal = learn_from_labels([(read_rgb(ROBOCUP / lab.image), lab.box) for lab in calib["20190606/r2"]])
    assert cal.glare_rule
    pipes = {}
    for rule in (False, True):
        pipes[rule] = VisionPipeline(VisionSettings(method="scored"), image_intrinsics(608, 800), CameraMount())
        pipes[rule].apply_calibration(msgspec.structs.replace(cal, glare_rule=rule))
    for name in ("cam3_20190606_204534.jpg", "cam3_20190606_204536.jpg"):
        lab = next(lab for lab in rest if lab.image.endswith(name))
        assert lab.box is not None
        rgb = read_rgb(ROBOCUP / lab.image)
        found = {}
        for rule, pipe in pipes.items():
            det = pipe.process_detailed(RgbdFrame(rgb, np.zeros((0, 0), np.uint16), 0.0, 0, pipe.intrinsics))
            found[rule] = det
        without, with_rule = found[False].perception.target, found[True].perception.target
        assert without.detected and not in_box(without.u_px, without.v_px, lab.box)
        assert with_rule.detected and in_box(with_rule.u_px, with_rule.v_px, lab.box)
        assert any(c.reason.startswith("next to glare") for c in found[True].candidates)


def _dark_ceiling_case(calib: dict[str, list[Label]], rest: list[Label], image: str) -> tuple[float, Label, dict[float, Detection]]:
    """The dark venue's calibration from ``calib``, and the pipeline's detection on the evaluation
    frame ``image`` without the ceiling rule (key 0.0) and with the learned one (its row)."""
    import msgspec

    from qbotd.perception.calibration import learn_from_labels
    from qbotd.perception.evaluation import image_intrinsics

    cal = learn_from_labels([(read_rgb(ROBOCUP / lab.image), lab.box) for lab in calib["20230709/r5"]])
    lab = next(lab for lab in rest if lab.image.endswith(image))
    assert lab.box is not None
    rgb = read_rgb(ROBOCUP / lab.image)
    found = {}
    for fraction in (0.0, cal.ceiling_row_fraction):
        pipe = VisionPipeline(VisionSettings(method="scored"), image_intrinsics(608, 800), CameraMount())
        pipe.apply_calibration(msgspec.structs.replace(cal, ceiling_row_fraction=fraction))
        found[fraction] = pipe.process_detailed(RgbdFrame(rgb, np.zeros((0, 0), np.uint16), 0.0, 0, pipe.intrinsics))
    return cal.ceiling_row_fraction, lab, found


@pytest.mark.slow
def test_ceiling_rule_rejects_the_lens_flare_above_the_dark_venues_field() -> None:
    """Dark venue, headline split: the wrong candidates the calibration frames show are all above
    their balls (ceiling lamps), so the ceiling rule is learned; the haze beside a lamp that won
    in cam0_20230709_105326 is rejected by it and the ball wins."""
    from qbotd.perception.evaluation import in_box

    calib, rest = split_calibration(read_labels(ROBOCUP / "ball_boxes_pixels.csv"), 5)
    ceiling, lab, found = _dark_ceiling_case(calib, rest, "cam0_20230709_105326.jpg")
    assert lab.box is not None
    assert 0.1 < ceiling < 0.25  # the top fifth of the 800 px image
    without, with_rule = found[0.0].perception.target, found[ceiling].perception.target
    assert without.detected and without.v_px < 100 and not in_box(without.u_px, without.v_px, lab.box)
    assert with_rule.detected and in_box(with_rule.u_px, with_rule.v_px, lab.box)
    assert any(c.reason.startswith("above the field") for c in found[ceiling].candidates)


@pytest.mark.slow
def test_ceiling_is_learned_though_a_calibration_frame_has_a_wrong_candidate_as_low_as_a_ball() -> None:
    """Dark venue, random split seed 0: one calibration frame's wrong candidates (people at the
    field's edge, rows 358-398) lie lower than the highest calibration ball's top (row 244), which
    kept the ceiling rule off; the lamps' candidates above every ball now set it, and the lamp
    at row 116 of cam0_20230709_104538 is rejected by it.  (That lamp won the frame until the
    coarse rectangle rule judged blobs on their own grid; the ball, a 29×16 px half-hidden one,
    now wins with or without the rule.)"""
    from qbotd.perception.evaluation import in_box

    calib, rest = sample_calibration(read_labels(ROBOCUP / "ball_boxes_pixels.csv"), 5, 0)
    ceiling, lab, found = _dark_ceiling_case(calib, rest, "cam0_20230709_104538.jpg")
    assert lab.box is not None
    tops = [b[1] - max(b[2], b[3]) / 2 for b in (c.box for c in calib["20230709/r5"]) if b is not None]
    assert 0.1 < ceiling < min(tops) / 800  # below the lamps, above every calibration ball

    def lamps(d: Detection) -> list[str]:
        return [c.reason for c in d.candidates if c.v_px < ceiling * 800 and abs(c.v_px - 116) < 10]

    assert lamps(found[0.0]) == [""]  # accepted without the rule
    assert [r.split(":")[0] for r in lamps(found[ceiling])] == ["above the field"]
    with_rule = found[ceiling].perception.target
    assert with_rule.detected and in_box(with_rule.u_px, with_rule.v_px, lab.box)


@pytest.mark.slow
def test_ceiling_is_learned_from_the_fallback_searchs_wrong_candidates(monkeypatch: pytest.MonkeyPatch) -> None:
    """Dark venue, random split seed 2: the coarse search accepts nothing but the ball in its
    five calibration frames, so without the full-resolution search's candidates there is no
    ceiling; with them it is learned, and the lamp at row 120 of cam0_20230709_104538 is
    rejected by it (it won that frame until the coarse rectangle rule judged blobs on their
    own grid; the ball now wins with or without the rule)."""
    from qbotd.perception.calibration import learn_from_labels
    from qbotd.perception.evaluation import in_box

    calib, rest = sample_calibration(read_labels(ROBOCUP / "ball_boxes_pixels.csv"), 5, 2)
    ceiling, lab, found = _dark_ceiling_case(calib, rest, "cam0_20230709_104538.jpg")
    assert lab.box is not None
    assert 0.1 < ceiling < 0.25

    def lamps(d: Detection) -> list[str]:
        return [c.reason for c in d.candidates if c.v_px <= ceiling * 800 and abs(c.v_px - 120) < 10]

    assert lamps(found[0.0]) == [""]  # accepted without the rule
    assert [r.split(":")[0] for r in lamps(found[ceiling])] == ["above the field"]
    with_rule = found[ceiling].perception.target
    assert with_rule.detected and in_box(with_rule.u_px, with_rule.v_px, lab.box)
    monkeypatch.setattr(VisionPipeline, "fallback_candidates", lambda self, frame, coarse: ())
    coarse_only = learn_from_labels([(read_rgb(ROBOCUP / c.image), c.box) for c in calib["20230709/r5"]])
    # No wrong candidate above the balls: the ceiling lies midway between the top edge and them.
    tops = [b[1] - max(b[2], b[3]) / 2 for b in (c.box for c in calib["20230709/r5"]) if b is not None]
    assert coarse_only.ceiling_row_fraction == round(min(tops) / 800 / 2.0, 4)


@pytest.mark.slow
def test_coarse_rectangle_rule_judges_a_blob_on_its_own_grid(monkeypatch: pytest.MonkeyPatch) -> None:
    """Bright venue, random split seed 10: the clean 45 px ball of cam3_20190606_204355 fills 91 %
    of its box at the coarse (1/2) scale — pixelation, not a rectangle — and is found because
    the rectangle margin uses its radius on that grid (``Candidate.grid_px``); with coarse blobs
    reported as if measured at full resolution it is rejected as "not round"."""
    import dataclasses

    from qbotd.perception import blobs
    from qbotd.perception.calibration import learn_from_labels
    from qbotd.perception.evaluation import image_intrinsics, in_box

    calib, rest = sample_calibration(read_labels(ROBOCUP / "ball_boxes_pixels.csv"), 5, 10)
    cal = learn_from_labels([(read_rgb(ROBOCUP / c.image), c.box) for c in calib["20190606/r2"]])
    lab = next(lab for lab in rest if lab.image.endswith("cam3_20190606_204355.jpg"))
    assert lab.box is not None
    rgb = read_rgb(ROBOCUP / lab.image)

    def target() -> object:
        pipe = VisionPipeline(VisionSettings(method="scored"), image_intrinsics(608, 800), CameraMount())
        pipe.apply_calibration(cal)
        return pipe.process(RgbdFrame(rgb, np.zeros((0, 0), np.uint16), 0.0, 0, pipe.intrinsics)).target

    found = target()
    assert found.detected and in_box(found.u_px, found.v_px, lab.box)  # type: ignore[attr-defined]
    measured = blobs.components
    monkeypatch.setattr(blobs, "components", lambda *a, **k: [dataclasses.replace(c, grid_px=1) for c in measured(*a, **k)])
    ablated = target()
    assert not ablated.detected and "not round" in ablated.reason  # type: ignore[attr-defined]


@pytest.mark.slow
def test_field_coloured_rule_rejects_a_carpet_patch_in_a_frame_without_a_ball() -> None:
    """Bright venue, random split seed 1: in cam1_20190606_204307 (no ball; camera 1 renders the
    carpet lighter) a 63 px patch of carpet passes the colour model and wins; its own pixels are
    field colour, and with the field-coloured rule (learned: no calibration ball's are) it is
    rejected and the frame has no target."""
    import msgspec

    from qbotd.perception.calibration import learn_from_labels
    from qbotd.perception.evaluation import image_intrinsics

    calib, rest = sample_calibration(read_labels(ROBOCUP / "ball_boxes_pixels.csv"), 5, 1)
    cal = learn_from_labels([(read_rgb(ROBOCUP / c.image), c.box) for c in calib["20190606/r2"]])
    assert cal.field_coloured_rule
    lab = next(lab for lab in rest if lab.image.endswith("cam1_20190606_204307.jpg"))
    assert lab.box is None
    rgb = read_rgb(ROBOCUP / lab.image)
    found = {}
    for rule in (False, True):
        pipe = VisionPipeline(VisionSettings(method="scored"), image_intrinsics(608, 800), CameraMount())
        pipe.apply_calibration(msgspec.structs.replace(cal, field_coloured_rule=rule))
        found[rule] = pipe.process(RgbdFrame(rgb, np.zeros((0, 0), np.uint16), 0.0, 0, pipe.intrinsics)).target
    assert found[False].detected and found[False].radius_px > 40
    assert not found[True].detected and "field-coloured" in found[True].reason


@pytest.mark.slow
def test_dark_headline_calibration_meets_an_exact_tie_and_takes_the_stricter_option(monkeypatch: pytest.MonkeyPatch) -> None:
    """Dark venue, headline split: plain ratio 15 and ratio 30 with its weak level at 15 score
    the same in every leave-one-out fold (the hysteresis found no blob without a seed at 30),
    the best of all options; of that plateau of two the stricter, 30 with the weak level, is
    taken."""
    from qbotd.perception import calibration

    seen: list[dict[tuple[int, float, float], list[tuple[int, float]]]] = []
    choose = calibration.choose_threshold

    def spy(folds: dict[tuple[int, float, float], list[tuple[int, float]]]) -> tuple[int, float, float]:
        seen.append({g: list(v) for g, v in folds.items()})
        return choose(folds)

    monkeypatch.setattr(calibration, "choose_threshold", spy)
    calib, _rest = split_calibration(read_labels(ROBOCUP / "ball_boxes_pixels.csv"), 5)
    cal = calibration.learn_from_labels([(read_rgb(ROBOCUP / lab.image), lab.box) for lab in calib["20230709/r5"]])
    (folds,) = seen
    totals = {g: (sum(h for h, _ in v), sum(m for _, m in v)) for g, v in folds.items()}
    assert folds[(4, 15.0, 0.0)] == folds[(4, 30.0, 1.0)]
    assert totals[(4, 15.0, 0.0)] == max(totals.values())
    assert (cal.lut_bits, cal.lut_threshold) == (4, calibration._threshold(30.0)) and cal.lut_weak_threshold > 0


@pytest.mark.slow
def test_learned_calibration_beats_plain_hsv_threshold(robocup_result: dict[str, object]) -> None:
    labels = read_labels(ROBOCUP / "ball_boxes_pixels.csv")
    _, rest = split_calibration(labels, 5)
    plain = evaluate(ROBOCUP, rest, VisionSettings(method="scored"))
    assert robocup_result["detection_rate"] > plain["detection_rate"] + 0.2  # type: ignore[operator]


def kinect_pipeline() -> VisionPipeline:
    return VisionPipeline(VisionSettings(method="scored"), CameraIntrinsics(), CameraMount())


def test_kinect_depth_decoded_in_metres_with_holes() -> None:
    depth = read_depth_mm(KINECT / "TUM_depth.png", 1 / 5000)
    assert depth.dtype == np.uint16 and depth.shape == (480, 640)
    holes = float((depth == 0).mean())
    assert 0.15 < holes < 0.25
    valid_m = depth[depth > 0] / 1000.0
    assert 1.40 < valid_m.min() < 1.50 and 9.2 < valid_m.max() < 9.4


def test_kinect_frame_has_no_false_target() -> None:
    rgb = read_rgb(KINECT / "TUM_color.png")
    depth = read_depth_mm(KINECT / "TUM_depth.png", 1 / 5000)
    det = kinect_pipeline().process_detailed(RgbdFrame(rgb, depth, 1.0, 7, CameraIntrinsics()))
    p = det.perception
    assert p.target.detected is False and p.frame_seq == 7
    assert "size does not match depth" in p.target.reason
    # The yellow-ish candidates were measured against real depth, in metres.
    ranges = [c.range_m for c in det.candidates if math.isfinite(c.range_m)]
    assert ranges and all(1.4 < r < 9.5 for r in ranges)
    assert 0.5 < p.obstacles.valid_fraction <= 1.0
    assert len(p.obstacles.sectors_free) == 7


def test_kinect_frame_without_depth_rejects_nothing_by_size_but_stays_unsure() -> None:
    rgb = read_rgb(KINECT / "TUM_color.png")
    target = kinect_pipeline().process(RgbdFrame(rgb, np.zeros((0, 0), np.uint16), 0.0, 0, CameraIntrinsics())).target
    # No depth: the size check is skipped, so only shape can reject; confidence stays lower.
    assert target.confidence <= 0.7
    assert math.isnan(target.range_m)


def test_random_calibration_split_is_seeded_and_per_subset() -> None:
    labels = read_labels(ROBOCUP / "ball_boxes_pixels.csv")
    calib, rest = sample_calibration(labels, 5, seed=3)
    again, _ = sample_calibration(labels, 5, seed=3)
    other, _ = sample_calibration(labels, 5, seed=4)
    assert calib == again and calib != other
    assert sorted(calib) == ["20190606/r2", "20230709/r5"]
    for subset, chosen in calib.items():
        assert len(chosen) == 5 and all(lab.box is not None and lab.subset == subset for lab in chosen)
    chosen_images = {lab.image for c in calib.values() for lab in c}
    assert len(rest) == len(labels) - 10 and not chosen_images & {lab.image for lab in rest}
    first, _ = split_calibration(labels, 5)
    assert calib != first
