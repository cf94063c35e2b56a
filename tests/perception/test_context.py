"""Context rules learned at calibration: the ball lies on the field; it is not next to glare; it
is below the ceiling; a ball shortened from below.

Scenes are drawn with OpenCV (a green field below a white wall, yellow discs, seeded noise), so
the geometry is exact and each rule can be shown to change the outcome.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from qbotd.perception.calibration import ColorCalibration, learn_from_labels
from qbotd.testing.vision import BALL_RGB, FIELD_RGB, calibration, frame, make_pipeline, scene


def test_field_rule_is_learned_and_rejects_a_ball_coloured_disc_above_the_field() -> None:
    cal = calibration()
    assert cal.field_min_fraction > 0.0
    lo, hi = cal.field_hsv_lower, cal.field_hsv_upper
    import cv2

    field_hue = int(cv2.cvtColor(np.uint8([[FIELD_RGB]]), cv2.COLOR_RGB2HSV)[0, 0, 0])
    assert lo[0] <= field_hue <= hi[0]
    pipe = make_pipeline()
    pipe.apply_calibration(cal)
    # A same-colour disc on the wall, bigger than the ball on the field: it would win on size.
    on_wall_and_field = scene([(150, 90, 18), (450, 350, 11)], seed=10)
    det = pipe.process_detailed(frame(on_wall_and_field))
    t = det.perception.target
    assert t.detected and abs(t.u_px - 450) < 2 and abs(t.v_px - 350) < 2
    wall = [c for c in det.candidates if abs(c.u_px - 150) < 3]
    assert wall and wall[0].reason.startswith("not on the field")
    # Only the wall disc: no target, and the reason says why.
    only_wall = pipe.process(frame(scene([(150, 90, 18)], seed=11))).target
    assert not only_wall.detected and "not on the field" in only_wall.reason
    # Without the field rule (and the ceiling, midway above these balls) the same pipeline takes the wall disc.
    plain = make_pipeline()
    plain.apply_calibration(ColorCalibration(**{**_fields(cal), "field_min_fraction": 0.0, "ceiling_row_fraction": 0.0}))
    assert plain.process(frame(scene([(150, 90, 18)], seed=11))).target.detected


def test_field_coloured_rule_rejects_a_patch_of_the_field_that_passes_the_colour_model(tmp_path: object) -> None:
    """With the field rule, a candidate most of whose own pixels are field colour is a patch of
    the field (a lighter carpet, a reflection), not a ball on it: learned when no calibration
    ball is, and checked on a candidate's full-resolution pixels."""
    from pathlib import Path

    import msgspec

    from qbotd.perception.blobs import Candidate
    from qbotd.perception.calibration import load_calibration, save_calibration

    cal = calibration()
    assert cal.field_min_fraction > 0.0 and cal.field_coloured_rule
    img = scene([(450, 350, 11)], seed=12)
    r = 9
    patch = Candidate(300.0, 400.0, float(np.pi * r * r), (300 - r, 400 - r, 2 * r + 1, 2 * r + 1),
                      hull_area_px=float(np.pi * r * r), component=np.full((2 * r + 1, 2 * r + 1), 255, np.uint8))
    ball = Candidate(450.0, 350.0, float(np.pi * 121), (439, 339, 23, 23), hull_area_px=float(np.pi * 121),
                     component=np.full((23, 23), 255, np.uint8))
    pipe = make_pipeline()
    pipe.apply_calibration(cal)
    checked = pipe._check(img, patch, None, pipe.intrinsics)
    assert checked.reason.startswith("field-coloured")
    assert not pipe._check(img, ball, None, pipe.intrinsics).reason  # the ball's own pixels are not
    pipe.apply_calibration(msgspec.structs.replace(cal, field_coloured_rule=False))
    assert not pipe._check(img, patch, None, pipe.intrinsics).reason
    # Not learned when a calibration ball's own pixels are field colour (a ball blended into
    # the carpet: field-coloured candidates may be balls in this venue).
    samples = []
    for i, (u, v, rb) in enumerate([(200, 300, 14), (420, 330, 12), (320, 260, 10), (120, 400, 16), (520, 280, 11)]):
        img_i = scene([(u, v, rb)], seed=60 + i)
        if i == 1:
            import cv2

            cv2.circle(img_i, (u, v), rb, (45, 175, 55), -1)  # field-coloured, a little brighter
        samples.append((img_i, (float(u), float(v), 2.0 * rb + 1, 2.0 * rb + 1)))
    blended = learn_from_labels(samples, source="test")
    assert blended.field_min_fraction > 0.0 and not blended.field_coloured_rule
    # The rule survives the calibration file.
    path = Path(str(tmp_path)) / "cal.toml"
    save_calibration(cal, path)
    assert load_calibration(path).field_coloured_rule


def test_no_field_rule_when_the_calibration_balls_are_not_surrounded_by_one_colour() -> None:
    import cv2

    samples = []
    for i, (u, v) in enumerate([(200, 300), (420, 330), (320, 260)]):
        img = scene([(u, v, 12)], seed=20 + i)
        cv2.circle(img, (u, v), 45, (10, 10, 10), -1)  # every ball in a black robot's shadow
        cv2.circle(img, (u, v), 12, BALL_RGB, -1)
        samples.append((img, (float(u), float(v), 25.0, 25.0)))
    assert learn_from_labels(samples).field_min_fraction == 0.0


LAMP_RGB = (255, 255, 255)


def with_lamp(img: npt.NDArray[np.uint8], u: int, v: int, r: int) -> npt.NDArray[np.uint8]:
    """``img`` with a clipped-white disc (a lamp, drawn after the noise so it stays clipped)."""
    import cv2

    out = img.copy()
    cv2.circle(out, (u, v), r, LAMP_RGB, -1)
    return out


def test_glare_rule_is_learned_and_rejects_a_ball_coloured_disc_next_to_a_lamp() -> None:
    cal = calibration()
    assert cal.glare_rule  # no calibration ball has clipped white around it (the wall is 225)
    # A ball-coloured disc beside a lamp (its flare), bigger than the ball elsewhere on the field.
    img = with_lamp(scene([(200, 330, 16), (450, 350, 11)], seed=12), 200 + 40, 330, 8)
    pipe = make_pipeline()
    pipe.apply_calibration(cal)
    det = pipe.process_detailed(frame(img))
    t = det.perception.target
    assert t.detected and abs(t.u_px - 450) < 2 and abs(t.v_px - 350) < 2
    flare = [c for c in det.candidates if abs(c.u_px - 200) < 3]
    assert flare and flare[0].reason.startswith("next to glare")
    # Without the rule the bigger disc wins.
    plain = make_pipeline()
    plain.apply_calibration(ColorCalibration(**{**_fields(cal), "glare_rule": False}))
    t = plain.process(frame(img)).target
    assert t.detected and abs(t.u_px - 200) < 2
    # A lamp far from the ball (beyond max(4 r, r + 16 px)) does not matter.
    far = with_lamp(scene([(450, 350, 11)], seed=13), 450 + 80, 350, 8)
    assert pipe.process(frame(far)).target.detected


def test_no_glare_rule_when_a_calibration_ball_has_clipped_white_around_it(tmp_path: object) -> None:
    from pathlib import Path

    from qbotd.perception.calibration import load_calibration, save_calibration

    balls = [(200, 300, 14), (420, 330, 12), (320, 260, 10), (120, 400, 16), (520, 280, 11)]
    samples = []
    for i, (u, v, r) in enumerate(balls):
        img = scene([(u, v, r)], seed=40 + i)
        if i == 2:  # one ball beside a lamp is enough: glare and the ball meet in this venue
            img = with_lamp(img, u + 2 * r + 6, v, 5)
        samples.append((img, (float(u), float(v), 2.0 * r + 1, 2.0 * r + 1)))
    assert not learn_from_labels(samples).glare_rule
    # Two clean balls are too few to learn it from.
    clean = [
        (scene([(u, v, r)], seed=50 + i), (float(u), float(v), 2.0 * r + 1, 2.0 * r + 1))
        for i, (u, v, r) in enumerate(balls[:2])
    ]
    assert not learn_from_labels(clean).glare_rule
    # The rule survives the calibration file.
    path = Path(str(tmp_path)) / "cal.toml"
    save_calibration(calibration(), path)
    assert load_calibration(path).glare_rule


def shadowed_scene(ball: tuple[int, int, int], seed: int, haze: tuple[int, int, int] | None = None) -> npt.NDArray[np.uint8]:
    """A ball in a black robot's shadow (so no field rule is learned), optionally with a
    ball-coloured blob elsewhere (a lamp's haze high up, or something on the floor)."""
    import cv2

    u, v, r = ball
    img = scene([], seed=seed)
    cv2.circle(img, (u, v), 4 * r, (10, 10, 10), -1)
    cv2.circle(img, (u, v), r, BALL_RGB, -1)
    if haze is not None:
        cv2.circle(img, haze[:2], haze[2], BALL_RGB, -1)
    return img


CEILING_BALLS = [(200, 300, 12), (420, 330, 12), (320, 280, 10), (150, 380, 14), (500, 350, 11)]


def ceiling_samples(
    hazes: list[tuple[int, int, int]], seed: int, *, lamp: bool = True
) -> list[tuple[npt.NDArray[np.uint8], tuple[float, float, float, float]]]:
    """Calibration frames: ``CEILING_BALLS`` in a robot's shadow, one haze blob each, labelled;
    with ``lamp``, a clipped-white lamp beside each haze blob (its glare ring)."""
    out = []
    for i, (ball, haze) in enumerate(zip(CEILING_BALLS, hazes, strict=True)):
        img = shadowed_scene(ball, seed + i, haze)
        if lamp:
            img = with_lamp(img, haze[0] + haze[2] + 8, haze[1], 4)
        out.append((img, (float(ball[0]), float(ball[1]), 2.0 * ball[2] + 1, 2.0 * ball[2] + 1)))
    return out


def ball_beats_high_haze(cal: ColorCalibration, seed: int) -> bool:
    """With ``cal``, the ball (not a bigger ball-coloured haze blob high on the wall) is found."""
    pipe = make_pipeline()
    pipe.apply_calibration(cal)
    t = pipe.process(frame(shadowed_scene((300, 320, 12), seed, (450, 50, 14)))).target
    return t.detected and abs(t.u_px - 300) < 2


def test_ceiling_rule_is_learned_from_wrong_candidates_above_every_calibration_ball(tmp_path: object) -> None:
    from pathlib import Path

    from qbotd.perception.calibration import load_calibration, save_calibration

    # On the wall, far above every ball.
    cal = learn_from_labels(ceiling_samples([(100 + 100 * i, 60, 9) for i in range(5)], 60), source="test")
    assert cal.field_min_fraction == 0.0  # the field rule cannot say it: the balls sit in shadow
    assert 60.0 / 480 < cal.ceiling_row_fraction < 268.0 / 480  # below the haze centres, above every ball
    path = Path(str(tmp_path)) / "cal.toml"
    save_calibration(cal, path)
    assert load_calibration(path).ceiling_row_fraction == cal.ceiling_row_fraction
    pipe = make_pipeline()
    pipe.apply_calibration(cal)
    high = pipe.process_detailed(frame(shadowed_scene((300, 320, 12), 70, (450, 50, 14))))
    t = high.perception.target
    assert t.detected and abs(t.u_px - 300) < 2  # the bigger haze blob would win on size
    assert any(c.reason.startswith("above the field") and abs(c.u_px - 450) < 3 for c in high.candidates)
    plain = make_pipeline()
    plain.apply_calibration(ColorCalibration(**{**_fields(cal), "ceiling_row_fraction": 0.0}))
    t = plain.process(frame(shadowed_scene((300, 320, 12), 70, (450, 50, 14)))).target
    assert t.detected and abs(t.u_px - 450) < 2


def test_a_wrong_candidate_above_the_balls_sets_the_ceiling_only_if_no_farther_ball_could_look_like_it() -> None:
    """A farther ball on the field lies higher and looks smaller: a haze blob above the balls
    that is smaller than the highest one (radius 9 against 10.5 px) and has no lamp beside it
    could be one (a shirt in the audience at the field's edge), and sets no ceiling; with a
    lamp's glare beside it (the other tests), or bigger than the highest ball (a banner), it does.
    Without one the ceiling lies midway between the image's top edge and the highest ball's top."""
    samples = ceiling_samples([(100 + 100 * i, 60, 9) for i in range(5)], 60, lamp=False)
    small = learn_from_labels(samples, source="test")
    top = min(box[1] - box[3] / 2.0 for _, box in samples) / 480
    assert small.ceiling_row_fraction == round(top / 2.0, 4)  # not the haze's bottom (row 69)
    big = learn_from_labels(ceiling_samples([(100 + 100 * i, 60, 13) for i in range(5)], 60, lamp=False), source="test")
    assert 60.0 / 480 < big.ceiling_row_fraction < 268.0 / 480
    assert ball_beats_high_haze(big, 70)


def test_ceiling_is_also_learned_from_wrong_candidates_only_the_full_resolution_search_finds() -> None:
    """Every calibration ball is found at the coarse scale, so the pipeline's fallback search
    never runs on those frames; their wrong candidate, a 3 px haze dot beside a lamp high on the
    wall, is lost
    in the shrink and only that search finds it.  The calibration runs it regardless, so the
    ceiling is learned from the dots (without it: none), and a bigger haze blob is rejected."""
    cal = learn_from_labels(ceiling_samples([(100 + 100 * i, 60, 3) for i in range(5)], 60), source="test")
    assert 60.0 / 480 < cal.ceiling_row_fraction < 268.0 / 480
    assert ball_beats_high_haze(cal, 70)


def test_a_wrong_candidate_as_low_as_a_ball_does_not_stop_the_ceiling_learned_above_the_balls() -> None:
    # One of them on the floor, below the balls.
    cal = learn_from_labels(ceiling_samples([(100 + 100 * i, 60 if i else 420, 9) for i in range(5)], 80), source="test")
    # Learned from the four hazes on the wall (they end at row 69), the floor one ignored: the
    # ceiling stays above every calibration ball (the highest one's top is row 270).
    assert 60.0 / 480 < cal.ceiling_row_fraction < 270.0 / 480
    assert ball_beats_high_haze(cal, 90)


def test_ceiling_midway_above_the_balls_when_every_wrong_candidate_lies_as_low_as_a_ball() -> None:
    """Wrong candidates below the balls' tops say nothing about the ceiling; with none above the
    balls the image's top edge is the nearest "not ball" there, and the ceiling lies midway
    between it and the highest ball's top."""
    # All on the floor, below the balls' tops.
    samples = ceiling_samples([(100 + 100 * i, 420, 9) for i in range(5)], 80)
    top = min(box[1] - box[3] / 2.0 for _, box in samples) / 480
    assert learn_from_labels(samples, source="test").ceiling_row_fraction == round(top / 2.0, 4)
    # Nor any wrong candidate at all (the drawn field scenes: the field rule rejects the rest);
    # the highest of their balls is (320, 260), radius 10.
    assert calibration().ceiling_row_fraction == round((260 - 10.5) / 480 / 2.0, 4)


def test_centre_of_a_ball_shaded_from_below_moves_towards_the_true_centre() -> None:
    pipe = make_pipeline()
    pipe.apply_calibration(calibration())
    u, v, r = 330, 320, 16
    shaded = scene([(u, v, r)], seed=30, shade_below_px=8)  # the lowest quarter is lost
    t = pipe.process(frame(shaded)).target
    assert t.detected
    ys, _ = np.nonzero(np.abs(shaded.astype(int) - BALL_RGB).sum(axis=2) < 60)
    visible_centroid_v = float(ys.mean())
    assert visible_centroid_v < v - 2.0  # what the visible pixels alone say
    assert abs(t.v_px - v) <= 1.0 and abs(t.u_px - u) <= 1.0


def _fields(cal: ColorCalibration) -> dict[str, object]:
    return {name: getattr(cal, name) for name in cal.__struct_fields__}
