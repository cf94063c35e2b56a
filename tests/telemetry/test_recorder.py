"""The MCAP recorder, read back with the independent ``mcap`` reader."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from qbotd.telemetry.mcap_recorder import McapRecorder
from qbotd.telemetry.protowire import decode_compressed_image, decode_pose_in_frame
from qbotd.telemetry.reading import open_recording

MakeRecording = Callable[..., Any]




def test_channels_schemas_counts_and_timestamps(make_recording: MakeRecording) -> None:
    path, stats, rec = make_recording(robots=2, duration_s=3.0, rate_hz=20.0, frame_hz=5.0, image_hz=2.0)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        schemas = {c.topic: (c.message_encoding, summary.schemas[c.schema_id].name) for c in summary.channels.values()}
        counts = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
        poses = [(decode_pose_in_frame(m.data), m.log_time) for _, _, m in reader.iter_messages(topics=["/qbot1/pose"])]
    assert schemas["/qbot1/pose"] == ("protobuf", "foxglove.PoseInFrame")
    assert schemas["/qbot2/tf"] == ("protobuf", "foxglove.FrameTransform")
    assert schemas["/qbot1/image"] == ("protobuf", "foxglove.CompressedImage")
    assert schemas["/qbot1/image/annotations"] == ("protobuf", "foxglove.ImageAnnotations")
    assert schemas["/qbot1/image/depth"] == ("protobuf", "foxglove.CompressedImage")
    assert schemas["/qbot1/log"] == ("protobuf", "foxglove.Log")
    assert schemas["/viz/scene"] == ("protobuf", "foxglove.SceneUpdate")
    assert schemas["/qbot1/target"] == ("json", "qbotd.TargetObservation")
    assert schemas["/qbot2/wheel_cmd"] == ("json", "qbotd.WheelCommand")
    assert schemas["/qbot1/mode"] == ("json", "qbotd.ModeChange")
    assert schemas["/world/target"] == ("json", "qbotd.World.target")
    steps = stats.steps
    assert counts["/qbot1/pose"] == counts["/qbot2/tf"] == counts["/world/target"] == steps == 60
    assert counts["/qbot1/target"] == counts["/qbot2/obstacles"] == 15  # 5 Hz for 3 s
    assert counts["/qbot1/mode"] == 2  # startup, tracking at 2 s (encircle comes at 5 s)
    # 2 Hz of the run's clock over 3 s: frames at 0.0, 0.6, 1.2, … (5 Hz frames, 0.5 s spacing)
    assert counts["/qbot1/image"] == counts["/qbot1/image/annotations"] == counts["/qbot1/image/depth"] == 5
    assert rec.stats().errors == 0 and rec.stats().dropped_queue == 0
    # timestamps are the given stamp_s in ns, in the log time and in the message header
    for k, (pose, log_time) in enumerate(poses):
        assert log_time == round(k / 20.0 * 1e9)
        assert math.isclose(pose.stamp_s, k / 20.0, abs_tol=1e-9)
        assert pose.frame_id == "world"


def test_payload_values_round_trip(make_recording: MakeRecording) -> None:
    path, _, _ = make_recording(robots=1, duration_s=1.0, image_format="png")
    rec = open_recording(path)
    assert not rec.truncated
    assert rec.metadata["qbotd"]["encircle_radius_m"] == "0.8"
    target = rec.json_on("/qbot1/target")
    assert target and all(p["detected"] is True for _, p in target)
    obstacles = rec.json_on("/qbot1/obstacles")
    assert obstacles[0][1]["nearest_m"] is None  # inf is not JSON: recorded as null
    image = decode_compressed_image(rec.on("/qbot1/image")[0].data)
    assert image.format == "png" and image.frame_id == "qbot1/camera"
    import cv2

    decoded = cv2.imdecode(np.frombuffer(image.data, np.uint8), cv2.IMREAD_COLOR)
    assert decoded is not None and decoded.shape == (480, 640, 3)
    depth = cv2.imdecode(np.frombuffer(decode_compressed_image(rec.on("/qbot1/image/depth")[0].data).data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert depth is not None
    assert depth.dtype == np.uint16 and depth.shape == (480, 640) and depth.max() == 3000


def test_bad_input_is_counted_never_raised(tmp_path: Path) -> None:
    rec = McapRecorder(tmp_path / "bad.mcap")
    rec.record("/qbot1/pose", 0.0, {"x_m": "not a number", "y_m": None})
    rec.record("/qbot1/mode", 0.1, {"mode": object()})  # not JSON: recorded as its str()
    rec.record("/qbot1/x", 0.2, None)  # type: ignore[arg-type]
    rec.record_image("/qbot1/image", 0.3, np.zeros((4,), np.uint8))
    rec.record("/qbot1/pose", 0.4, {"x_m": 1.0, "y_m": 2.0, "theta_rad": 0.5})
    rec.close()
    rec.record("/qbot1/pose", 0.5, {"x_m": 1.0})  # after close: ignored
    stats = rec.stats()
    assert stats.errors == 2  # the None payload and the 1-D image
    poses = [decode_pose_in_frame(m.data) for m in open_recording(tmp_path / "bad.mcap").on("/qbot1/pose")]
    assert [(p.x_m, p.y_m) for p in poses] == [(0.0, 0.0), (1.0, 2.0)]
    assert math.isclose(poses[1].yaw_rad, 0.5)


def test_full_queue_drops_oldest_and_counts(tmp_path: Path) -> None:
    rec = McapRecorder(tmp_path / "q.mcap", queue_size=10, poll_s=0.5)
    for i in range(1000):
        rec.record("/qbot1/mode", i * 0.001, {"mode": f"m{i}"})
    rec.close()
    stats = rec.stats()
    assert stats.dropped_queue + stats.accepted == 1000
    assert stats.dropped_queue >= 900
    kept = [p["mode"] for _, p in open_recording(tmp_path / "q.mcap").json_on("/qbot1/mode")]
    assert kept[-1] == "m999" and len(kept) == stats.accepted


def test_rotation_keeps_every_file_under_the_cap(make_recording: MakeRecording) -> None:
    cap = 1024 * 1024
    path, stats, rec = make_recording(robots=1, duration_s=4.0, image_hz=5.0, frame_hz=5.0, image_format="png", max_bytes=cap)
    parts = rec.paths()
    # Usually 3+ parts; on a loaded machine the writer falls behind, images are replaced in their
    # latest-value slot (``dropped_images``) and fewer bytes need fewer parts — but always 2+.
    assert len(parts) >= 2 and parts[0] == path
    assert [p.name for p in parts[1:]] == [f"run-{k:03d}.mcap" for k in range(1, len(parts))]
    total_poses = 0
    last = -1
    for part in parts:
        assert part.stat().st_size <= cap
        recording = open_recording(part)
        assert not recording.truncated
        assert recording.metadata["qbotd"]["part"] == str(parts.index(part))
        times = [m.log_time_ns for m in recording.on("/qbot1/pose")]
        total_poses += len(times)
        if times:
            assert times[0] > last
            last = times[-1]
    assert total_poses == stats.steps
    assert rec.stats().dropped_full == 0


def test_stop_mode_stops_at_the_cap(make_recording: MakeRecording) -> None:
    cap = 1024 * 1024
    path, stats, rec = make_recording(robots=1, duration_s=4.0, image_hz=5.0, frame_hz=5.0, image_format="png", max_bytes=cap, on_full="stop")
    assert rec.paths() == [path]
    assert path.stat().st_size <= cap
    assert rec.stats().dropped_full > 0
    recording = open_recording(path)
    assert not recording.truncated
    assert 0 < len(recording.on("/qbot1/pose")) < stats.steps
