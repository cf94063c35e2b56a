"""Thresholding, connectivity, blob choice, the overlay marker, and the alternatives."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from qbotd.core.camera import CameraIntrinsics
from qbotd.perception.blobs import components
from qbotd.perception.overlay import RED, draw_overlay
from qbotd.testing.vision import frame, make_pipeline
from qbotd.world import synthetic

YELLOW = (235, 205, 30)


def canvas() -> np.ndarray:
    return np.full((480, 640, 3), (60, 90, 60), np.uint8)


def test_connectivity_4_vs_8() -> None:
    mask = np.zeros((20, 20), np.uint8)
    mask[5:10, 5:10] = 255
    mask[10:15, 10:15] = 255  # touches the first square only at a corner
    assert len(components(mask, 8, 1, 1)) == 1
    assert len(components(mask, 4, 1, 1)) == 2


def test_min_area_and_scale() -> None:
    mask = np.zeros((20, 20), np.uint8)
    mask[2:4, 2:4] = 255  # 4 px at 1/2 resolution = 16 full-resolution px
    assert components(mask, 8, 16, 2)[0].area_px == 16
    assert components(mask, 8, 17, 2) == []


@pytest.mark.parametrize("space", ["hsv", "rgb"])
def test_both_colour_spaces_find_a_disc(space: str) -> None:
    img = canvas()
    cv2.circle(img, (400, 200), 25, YELLOW, -1)
    t = make_pipeline(color_space=space).process(frame(img)).target
    assert t.detected and abs(t.u_px - 400) < 0.5 and abs(t.v_px - 200) < 0.5
    assert abs(t.radius_px - 25) < 1.5
    assert t.bearing_rad < 0  # right of centre is negative (REP-103)


def test_scored_rejects_a_bigger_rectangle_of_the_same_colour() -> None:
    img = canvas()
    cv2.rectangle(img, (30, 30), (230, 180), YELLOW, -1)  # a shirt or a poster
    cv2.circle(img, (450, 350), 20, YELLOW, -1)
    scored = make_pipeline().process(frame(img)).target
    largest = make_pipeline(method="largest").process(frame(img)).target
    assert scored.detected and abs(scored.u_px - 450) < 0.5
    assert largest.detected and abs(largest.u_px - 130) < 1  # the seed's rule takes the poster


def test_coarse_discs_are_judged_round_on_their_own_grid() -> None:
    """At the coarse (1/2) scale a small disc's fill depends on where it falls on the grid; the
    rectangle margin (``blobs.rectangle_fill``) then uses its radius in coarse pixels, so no
    6–15 px disc at any of 16 sub-pixel offsets is called a rectangle there (measured as if
    on the full-resolution grid, some are), while rectangles still are."""
    import dataclasses

    from qbotd.perception.blobs import shape_reason
    from qbotd.perception.pipeline import _color_proposals, _shrink

    pipe = make_pipeline()
    own_grid = full_grid = 0
    for r in range(6, 16):
        for k in range(16):
            big = np.full((960, 1280, 3), (60, 90, 60), np.uint8)
            cv2.circle(big, (640 + 2 * (k % 4), 480 + 2 * (k // 4)), 8 * r, YELLOW, -1)
            img = cv2.GaussianBlur(cv2.resize(big, (160, 120), interpolation=cv2.INTER_AREA), (0, 0), 0.15 * r)
            (c,) = _color_proposals(pipe, _shrink(img, 2), 2)
            assert c.grid_px == 2
            own_grid += bool(shape_reason(c))
            full_grid += bool(shape_reason(dataclasses.replace(c, grid_px=1)))
    assert own_grid == 0 and full_grid > 0
    for w in range(18, 40, 3):
        img = np.full((120, 160, 3), (60, 90, 60), np.uint8)
        cv2.rectangle(img, (40, 30), (40 + w, 30 + int(0.7 * w)), YELLOW, -1)
        (c,) = _color_proposals(pipe, _shrink(img, 2), 2)
        assert "not round" in shape_reason(c)


def test_rejection_reason_is_reported() -> None:
    img = canvas()
    cv2.rectangle(img, (30, 30), (230, 180), YELLOW, -1)
    t = make_pipeline().process(frame(img)).target
    assert not t.detected and "not round" in t.reason and "rectangle" in t.reason


def test_depth_rejects_a_ball_of_the_wrong_size() -> None:
    img = canvas()
    cv2.circle(img, (320, 240), 60, YELLOW, -1)
    depth = np.full((480, 640), 3000, np.uint16)  # 3 m: a 0.24 m ball would be ~21 px radius
    t = make_pipeline().process(frame(img, depth)).target
    assert not t.detected and "size does not match depth" in t.reason
    near = np.full((480, 640), 920, np.uint16)  # ~1.0 m to the centre: ~60 px
    ok = make_pipeline().process(frame(img, near)).target
    assert ok.detected and abs(ok.range_m - 1.005) < 0.03 and ok.confidence > 0.7


def test_overlay_marker_outline_and_text() -> None:
    img = canvas()
    cv2.circle(img, (300, 220), 30, YELLOW, -1)
    pipe = make_pipeline()
    det = pipe.process_detailed(frame(img))
    out = draw_overlay(img, det)
    u, v = round(det.perception.target.u_px), round(det.perception.target.v_px)
    assert (u, v) == (300, 220)
    assert np.all(out[v - 1 : v + 2, u - 1 : u + 2] == RED)
    assert not np.all(out[v - 2 : v + 3, u - 2 : u + 3] == RED)  # exactly 3×3
    assert np.all(img[v, u] == YELLOW)  # input untouched
    outline = np.all(out == (0, 220, 0), axis=2)
    ys, xs = np.nonzero(outline)
    assert outline.sum() > 100 and abs(xs.mean() - 300) < 2 and np.hypot(xs - 300, ys - 220).max() < 32
    assert np.any(out[2:16, 4:200] != img[2:16, 4:200])  # the text line


def test_hough_finds_the_synthetic_ball() -> None:
    f = next(synthetic.frames(CameraIntrinsics(), 1, seed=1, ranges_m=(1.5, 2.0)))
    t = make_pipeline(method="hough").process(frame(f.rgb, f.depth_mm)).target
    assert t.detected and math.hypot(t.u_px - f.visible_u_px, t.v_px - f.visible_v_px) < 4


def test_mog2_finds_the_moving_ball_with_a_still_camera() -> None:
    pipe = make_pipeline(method="mog2")
    bg = canvas()
    for i in range(30):  # learn the empty scene
        pipe.process(frame(bg, seq=i))
    img = bg.copy()
    cv2.circle(img, (200, 300), 22, YELLOW, -1)
    t = pipe.process(frame(img, seq=31)).target
    assert t.detected and abs(t.u_px - 200) < 2 and abs(t.v_px - 300) < 2
    blue = bg.copy()
    cv2.circle(blue, (420, 120), 22, (40, 90, 220), -1)  # moving, but not the target colour
    assert not make_pipeline(method="mog2").process(frame(blue)).target.detected
