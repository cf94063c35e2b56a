"""``qbotd vision …`` as a real subprocess: JSON keys, files written, one-line errors."""

from __future__ import annotations

import csv
import json
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest

from qbotd.perception.calibration import load_calibration
from qbotd.testing.checkout import KINECT, QBOTD, ROBOCUP, needs_data

EVAL_KEYS = {
    "images", "with_target", "detected", "detection_rate", "false_detections",
    "false_detection_rate", "centroid_error_px_median", "ms_per_frame_median",
}


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(QBOTD), "vision", *args], check=False, capture_output=True, text=True, timeout=120)


@needs_data
def test_detect_kinect_frame_json_and_overlay(tmp_path: Path) -> None:
    out = tmp_path / "overlay.png"
    r = run("detect", str(KINECT / "TUM_color.png"), "--depth", str(KINECT / "TUM_depth.png"),
            "--depth-scale", "0.0002", "--overlay", str(out), "--json")
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    assert data["detected"] is False and data["u_px"] is None and data["reason"]
    assert {"bearing_rad", "range_m", "x_m", "y_m", "confidence", "processing_ms", "candidates", "obstacles"} <= data.keys()
    assert all(c["reason"] for c in data["candidates"])
    assert len(data["obstacles"]["sectors_free"]) == len(data["obstacles"]["sector_bearings_rad"])
    overlay = cv2.imread(str(out))
    assert overlay is not None and overlay.shape == (480, 640, 3)


def test_detect_synthetic_ball_text_and_json(tmp_path: Path) -> None:
    img = np.full((480, 640, 3), (60, 90, 60), np.uint8)
    cv2.circle(img, (500, 120), 30, (30, 205, 235), -1)  # BGR of the target yellow
    path = tmp_path / "ball.png"
    cv2.imwrite(str(path), img)
    depth = np.full((480, 640), 1650, np.uint16)  # ~1.75 m: a 0.24 m ball is ~36 px radius
    dpath = tmp_path / "depth.png"
    cv2.imwrite(str(dpath), depth)
    text = run("detect", str(path), "--depth", str(dpath))
    assert text.returncode == 0 and text.stdout.startswith("target at (500.0, 120.0) px")
    data = json.loads(run("detect", str(path), "--depth", str(dpath), "--json").stdout)
    assert data["detected"] is True and abs(data["u_px"] - 500) < 0.5 and data["bearing_rad"] < 0
    from qbotd.perception.pipeline import DISC_MEDIAN_DEPTH

    # The learned method (the config's) reads depth over 0.8 of the circle: the centre's optical z
    # is the median surface depth + r·√(1 − 0.8²/2).
    z = 1.65 + 0.12 * DISC_MEDIAN_DEPTH
    expected = float(np.linalg.norm([(500 - 319.5) / 525 * z, (120 - 239.5) / 525 * z, z]))
    assert abs(data["range_m"] - expected) < 0.01 and data["x_m"] > 1.5 and data["y_m"] < 0


@pytest.mark.parametrize(
    ("make", "message"),
    [
        ("junk", "not a readable image"),
        ("missing", "no such file"),
        ("depth-size", "does not match the RGB image"),
        ("depth-8bit", "depth must be 16-bit"),
    ],
)
def test_detect_bad_input_one_line(tmp_path: Path, make: str, message: str) -> None:
    img = tmp_path / "img.png"
    cv2.imwrite(str(img), np.zeros((48, 64, 3), np.uint8))
    args = [str(img)]
    if make == "junk":
        img.write_bytes(b"\x89PNG garbage")
    elif make == "missing":
        args = [str(tmp_path / "nope.png")]
    elif make == "depth-size":
        d = tmp_path / "d.png"
        cv2.imwrite(str(d), np.zeros((10, 10), np.uint16))
        args += ["--depth", str(d)]
    else:
        d = tmp_path / "d.png"
        cv2.imwrite(str(d), np.zeros((48, 64), np.uint8))
        args += ["--depth", str(d)]
    r = run("detect", *args)
    assert r.returncode != 0 and message in r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr


def test_bad_calibration_file_is_one_line(tmp_path: Path) -> None:
    img = tmp_path / "img.png"
    cv2.imwrite(str(img), np.zeros((48, 64, 3), np.uint8))
    cal = tmp_path / "cal.toml"
    cal.write_text("lut_bits = 9\n")
    r = run("detect", str(img), "--calibration", str(cal))
    assert r.returncode != 0 and "lut_bits" in r.stderr and r.stderr.count("\n") == 1


@needs_data
@pytest.mark.slow
def test_calibrate_then_eval(tmp_path: Path) -> None:
    rows = list(csv.DictReader((ROBOCUP / "ball_boxes_pixels.csv").open()))
    dark = [r for r in rows if r["image"].startswith("20230709/")]
    calib, held_out = dark[:5], dark[5:25]
    cal = tmp_path / "cal.toml"
    r = run("calibrate", *[str(ROBOCUP / row["image"]) for row in calib],
            "--labels", str(ROBOCUP / "ball_boxes_pixels.csv"), "-o", str(cal), "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["frames"] == 5 and summary["frames_with_target"] == 5
    assert load_calibration(cal).color_space == "learned"

    labels = tmp_path / "labels.csv"
    with labels.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(held_out)
    r = run("eval", "--images", str(ROBOCUP), "--labels", str(labels), "--calibration", str(cal), "--json")
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    assert EVAL_KEYS <= data.keys()
    assert data["images"] == 20 and data["with_target"] == 20
    assert data["detected"] + data["false_detections"] <= data["images"]
    assert data["detection_rate"] == pytest.approx(data["detected"] / data["with_target"])
    assert data["false_detection_rate"] == pytest.approx(data["false_detections"] / data["images"])
    assert data["detection_rate"] >= 0.8
    table = run("eval", "--images", str(ROBOCUP), "--labels", str(labels), "--calibration", str(cal))
    assert table.returncode == 0 and table.stdout.splitlines()[0].split()[:3] == ["subset", "images", "target"]


def test_eval_and_calibrate_bad_labels(tmp_path: Path) -> None:
    labels = tmp_path / "labels.csv"
    labels.write_text("image,cx\nfoo.jpg,1\n")
    r = run("eval", "--images", str(tmp_path), "--labels", str(labels))
    assert r.returncode != 0 and "missing column(s)" in r.stderr
    img = tmp_path / "a.png"
    cv2.imwrite(str(img), np.zeros((48, 64, 3), np.uint8))
    labels.write_text("image,img_w,img_h,ball_cx,ball_cy,ball_w,ball_h\nother.png,64,48,,,,\n")
    r = run("calibrate", str(img), "--labels", str(labels), "-o", str(tmp_path / "c.toml"))
    assert r.returncode != 0 and "not listed in the labels file" in r.stderr
    labels.write_text("image,img_w,img_h,ball_cx,ball_cy,ball_w,ball_h\nmissing.png,64,48,,,,\n")
    r = run("eval", "--images", str(tmp_path), "--labels", str(labels))
    assert r.returncode != 0 and "no such file" in r.stderr


def _two_venue_set(root: Path) -> Path:
    """Two subsets (image directories) of drawn yellow balls on green, 6 labelled frames each
    (the ball's place and size vary; one frame per subset has no ball)."""
    rng = np.random.default_rng(5)
    rows = []
    for subset, floor in (("a/x", (40, 140, 50)), ("b/y", (30, 90, 40))):
        (root / subset).mkdir(parents=True)
        for i in range(6):
            img = np.full((120, 160, 3), floor, np.uint8)
            name = f"{subset}/f{i}.png"
            if i == 5:
                rows.append([name, 160, 120, "", "", "", ""])
            else:
                u, v, r = int(rng.integers(30, 130)), int(rng.integers(30, 90)), int(rng.integers(7, 14))
                cv2.circle(img, (u, v), r, (30, 205, 235), -1)  # BGR yellow
                rows.append([name, 160, 120, u, v, 2 * r + 1, 2 * r + 1])
            cv2.imwrite(str(root / name), img)
    labels = root / "labels.csv"
    with labels.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["image", "img_w", "img_h", "ball_cx", "ball_cy", "ball_w", "ball_h"])
        w.writerows(rows)
    return labels


def test_eval_seed_spread(tmp_path: Path) -> None:
    labels = _two_venue_set(tmp_path)
    r = run("eval", "--images", str(tmp_path), "--labels", str(labels), "--calibrate-sample", "3",
            "--seeds", "0-2", "--json")
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    assert data["calibrate_sample"] == 3 and data["seeds"] == [0, 1, 2] and len(data["runs"]) == 3
    for run_ in data["runs"]:
        # 3 of each subset's 5 balls calibrate; its other 2 balls and the empty frame are evaluated.
        assert run_["all"]["images"] == 6 and run_["all"]["with_target"] == 4
        assert run_["a/x"]["images"] == 3 and run_["b/y"]["images"] == 3
    for part in ("all", "a/x", "b/y"):
        s = data["spread"][part]["detection_rate"]
        values = [run_[part]["detection_rate"] for run_ in data["runs"]]
        assert (s["min"], s["max"]) == (min(values), max(values)) and s["min"] <= s["median"] <= s["max"]
    assert data["spread"]["all"]["detection_rate"]["min"] >= 0.75  # drawn discs: found
    one = json.loads(run("eval", "--images", str(tmp_path), "--labels", str(labels), "--calibrate-sample", "3",
                         "--seed", "1", "--json").stdout)
    assert one["seed"] == 1 and one["detected"] == data["runs"][1]["all"]["detected"]
    text = run("eval", "--images", str(tmp_path), "--labels", str(labels), "--calibrate-sample", "3", "--seeds", "0,2")
    assert text.returncode == 0 and "detection_rate min/median/max" in text.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--seeds", "0-3"], "--seeds needs --calibrate-sample N"),
        (["--calibrate-first", "2", "--calibrate-sample", "2"], "exclude each other"),
        (["--calibrate-sample", "-1"], "--calibrate-sample: expected a count >= 0"),
        (["--calibrate-sample", "2", "--seeds", "x-y"], "expected A-B or A,B,C"),
        (["--calibrate-sample", "2", "--seed", "-3"], "argument --seed: expected an integer >= 0"),
    ],
)
def test_eval_split_flags_bad(tmp_path: Path, args: list[str], message: str) -> None:
    labels = _two_venue_set(tmp_path)
    r = run("eval", "--images", str(tmp_path), "--labels", str(labels), *args)
    assert r.returncode != 0 and message in r.stderr and r.stderr.strip().count("\n") <= 2
