"""The fakenect recording writer: file names, headers and payloads exactly as fakenect parses them."""

from __future__ import annotations

import re
import struct
from pathlib import Path

import numpy as np
import pytest

from qbotd.codecs.kinect import RAW_TO_MM, mm_to_raw, raw_to_mm
from qbotd.core.robot import RgbdFrame
from qbotd.worldio.fakenect import read_recording, write_recording

# fakenect: sscanf(line, "%c-%lf-%u-%*s", &type, &seconds, &timestamp)
NAME = re.compile(r"^([adr])-(\d+\.\d{6})-(\d+)\.(pgm|ppm|dump)$")


def frames(n: int) -> list[tuple[np.ndarray, np.ndarray]]:  # type: ignore[type-arg]
    rng = np.random.default_rng(7)
    out = []
    for _ in range(n):
        rgb = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
        depth = rng.integers(500, 4000, (480, 640)).astype(np.uint16)
        depth[:20] = 0
        out.append((rgb, depth))
    return out


def test_layout_matches_fakenect(tmp_path: Path) -> None:
    data = frames(3)
    info = write_recording(tmp_path, data, rate_hz=30.0)
    assert info.frames == 3 and info.duration_s == pytest.approx(0.1)
    lines = (tmp_path / "INDEX.txt").read_text().splitlines()
    assert [line[0] for line in lines] == ["d", "r", "a"] * 3
    seconds = []
    for line in lines:
        match = NAME.match(line)
        assert match, line
        seconds.append(float(match.group(2)))
    assert seconds == sorted(seconds)
    assert seconds[3] - seconds[0] == pytest.approx(1 / 30, abs=1e-6)  # playback paces on these
    depth_file = (tmp_path / lines[0]).read_bytes()
    assert depth_file.startswith(b"P5 640 480 65535\n") and len(depth_file) == 17 + 640 * 480 * 2
    raw = np.frombuffer(depth_file[17:], dtype="<u2").reshape(480, 640)
    assert raw.max() <= 2047 and np.all(raw[:20] == 2047)
    rgb_file = (tmp_path / lines[1]).read_bytes()
    assert rgb_file.startswith(b"P6 640 480 255\n") and len(rgb_file) == 15 + 640 * 480 * 3
    assert rgb_file[15:] == data[0][0].tobytes()
    accel = (tmp_path / lines[2]).read_bytes()
    assert len(accel) == 12  # sizeof(freenect_raw_tilt_state)
    assert struct.unpack("<hhhbxi", accel)[:3] == (0, 819, 0)


def test_round_trip_within_depth_quantisation(tmp_path: Path) -> None:
    data = frames(2)
    write_recording(tmp_path, data)
    back = list(read_recording(tmp_path))
    assert len(back) == 2
    for (rgb, depth), (rgb2, depth2) in zip(data, back):
        assert np.array_equal(rgb, rgb2)
        assert np.array_equal(depth2 == 0, depth == 0)
        rel = np.abs(depth2.astype(float) - depth) / np.maximum(depth, 1)
        assert rel[depth > 0].max() < 0.015


def test_accepts_rgbd_frames_and_refuses_bad_shapes(tmp_path: Path) -> None:
    rgb, depth = frames(1)[0]
    write_recording(tmp_path / "a", [RgbdFrame(rgb=rgb, depth_mm=depth, stamp_s=0.0, seq=0)])
    assert len((tmp_path / "a" / "INDEX.txt").read_text().splitlines()) == 3
    with pytest.raises(ValueError, match="640×3 uint8"):
        write_recording(tmp_path / "b", [(rgb[:240], depth)])
    assert not (tmp_path / "b" / "INDEX.txt").exists()
    with pytest.raises(ValueError, match="uint16"):
        write_recording(tmp_path / "c", [(rgb, depth.astype(np.float32))])  # type: ignore[list-item]


def test_existing_recording_needs_overwrite(tmp_path: Path) -> None:
    write_recording(tmp_path, frames(2))
    with pytest.raises(FileExistsError):
        write_recording(tmp_path, frames(1))
    write_recording(tmp_path, frames(1), overwrite=True)
    assert len(list(tmp_path.glob("d-*.pgm"))) == 1
    assert len((tmp_path / "INDEX.txt").read_text().splitlines()) == 3


def test_depth_model_matches_the_reference_formula() -> None:
    for raw in (0, 400, 759, 900, 1000):
        z_m = 1.0 / (raw * -0.0030711016 + 3.3309495161)
        assert RAW_TO_MM[raw] == round(z_m * 1000)
    assert RAW_TO_MM[2047] == 0 and RAW_TO_MM[1084] == 0
    mm = np.array([0, 100, 800, 1500, 3000, 20000], dtype=np.uint16)
    assert raw_to_mm(mm_to_raw(mm)).tolist()[:1] == [0]
    assert mm_to_raw(mm).tolist()[1] == 2047 and mm_to_raw(mm).tolist()[-1] == 2047


def test_explicit_times_make_gaps(tmp_path: Path) -> None:
    write_recording(tmp_path, frames(3), times_s=[0.0, 0.1, 1.6], start_time_s=100.0)
    depth_lines = [line for line in (tmp_path / "INDEX.txt").read_text().splitlines() if line[0] == "d"]
    seconds = [float(NAME.match(line).group(2)) for line in depth_lines]  # type: ignore[union-attr]
    assert seconds == pytest.approx([100.0, 100.1, 101.6])
    with pytest.raises(ValueError, match="increasing"):
        write_recording(tmp_path / "x", frames(2), times_s=[0.0, 0.0])
    with pytest.raises(ValueError, match="more frames"):
        write_recording(tmp_path / "y", frames(2), times_s=[0.0])
