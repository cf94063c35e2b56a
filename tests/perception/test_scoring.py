"""Honest scoring: each image once, hits inside any ball box, per-image files, contact sheets."""

from __future__ import annotations

import csv
import json
import subprocess
from pathlib import Path

import cv2
import pytest

from qbotd.perception.evaluation import Label, Tally, group_by_image, judge, read_labels
from qbotd.testing.checkout import QBOTD, ROBOCUP, needs_data

VENUES = ROBOCUP.parent / "robocup-venues"


def test_a_detection_in_any_ball_box_is_a_hit_and_outside_all_is_false() -> None:
    boxes = [(100.0, 100.0, 20.0, 20.0), (300.0, 200.0, 40.0, 40.0)]
    assert judge(boxes, (305.0, 200.0)) == ("hit", 5.0)  # the second ball: not a false detection
    assert judge(boxes, (100.0, 103.0)) == ("hit", 3.0)
    outcome, error = judge(boxes, (200.0, 150.0))
    assert outcome == "false" and error != error  # NaN: no error for a false detection
    assert judge(boxes, None)[0] == "miss"
    assert judge([], None)[0] == "correct_reject"
    assert judge([], (1.0, 1.0))[0] == "false"


def test_an_image_with_two_balls_is_counted_once() -> None:
    rows = [
        Label("a/1.jpg", (10.0, 10.0, 4.0, 4.0)),
        Label("a/1.jpg", (50.0, 50.0, 4.0, 4.0)),
        Label("a/2.jpg", None),
    ]
    images = group_by_image(rows)
    assert [(im.image, len(im.boxes)) for im in images] == [("a/1.jpg", 2), ("a/2.jpg", 0)]
    t = Tally()
    for im, found in zip(images, [(50.0, 51.0), None], strict=True):
        t.add(im.boxes, found, 1.0)
    s = t.summary()
    assert (s["images"], s["with_target"], s["detected"], s["false_detections"]) == (2, 1, 1, 0)


def _eval(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(QBOTD), "vision", "eval", *args], check=False, capture_output=True, text=True, timeout=300)


@needs_data
@pytest.mark.skipif(not VENUES.is_dir(), reason="robocup-venues not present")
@pytest.mark.parametrize("suffix", [".csv", ".jsonl"])
def test_eval_writes_one_row_per_image_and_a_contact_sheet_of_the_failures(tmp_path: Path, suffix: str) -> None:
    # A venue folder with two-ball images: its label rows outnumber its images.
    rows = [lab for lab in read_labels(VENUES / "ball_boxes_pixels.csv") if lab.subset == "20260503/r4"]
    images = group_by_image(rows)
    assert len(rows) > len(images)
    labels = tmp_path / "labels.csv"
    with labels.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["image", "img_w", "img_h", "ball_cx", "ball_cy", "ball_w", "ball_h"])
        for lab in rows:
            w.writerow([lab.image, 608, 800, *(lab.box if lab.box else ("", "", "", ""))])
    per_image, sheet = tmp_path / f"per-image{suffix}", tmp_path / "sheet.png"
    r = _eval("--images", str(VENUES), "--labels", str(labels), "--per-image", str(per_image), "--contact-sheet", str(sheet), "--json")
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout)
    assert result["images"] == len(images)
    if suffix == ".csv":
        with per_image.open(newline="") as fh:
            written = list(csv.DictReader(fh))
    else:
        written = [json.loads(line) for line in per_image.read_text().splitlines()]
    assert sorted(row["image"] for row in written) == [im.image for im in images]
    outcomes = [row["outcome"] for row in written]
    assert outcomes.count("hit") == result["detected"]
    assert outcomes.count("false") == result["false_detections"]
    failures = outcomes.count("miss") + outcomes.count("false")
    png = cv2.imread(str(sheet))
    assert png is not None
    tiles = (png.shape[0] // 160) * (png.shape[1] // 160)
    assert tiles >= min(failures, 60) and (failures == 0 or tiles <= failures + 5)
