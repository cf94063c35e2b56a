"""The minimal protobuf decoder agrees with foxglove-sdk's encoder; overlay conversion."""

from __future__ import annotations

import math

import pytest
from foxglove.messages import CompressedImage, Timestamp
from hypothesis import given, settings
from hypothesis import strategies as st

from qbotd.core.observation import TargetObservation
from qbotd.telemetry.convert import image_annotations, pose_messages, target_annotations
from qbotd.telemetry.protowire import (
    WireError,
    as_bytes,
    as_double,
    as_str,
    decode_compressed_image,
    decode_fields,
    decode_pose_in_frame,
)

coord = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(coord, coord, st.floats(min_value=-3.1, max_value=3.1), st.floats(min_value=0.0, max_value=1e6))
def test_pose_round_trip(x: float, y: float, theta: float, stamp_s: float) -> None:
    pose, transform = pose_messages("qbot1", stamp_s, {"x_m": x, "y_m": y, "theta_rad": theta})
    back = decode_pose_in_frame(pose.encode())
    assert (back.x_m, back.y_m, back.frame_id) == (x, y, "world")
    assert back.yaw_rad == pytest.approx(theta, abs=1e-9)
    assert back.stamp_s == pytest.approx(stamp_s, abs=1e-9)
    tf = decode_fields(transform.encode())
    assert as_str(tf, 3) == "qbot1/base_link"  # child_frame_id


@settings(max_examples=50, deadline=None)
@given(st.binary(max_size=3000), st.sampled_from(["jpeg", "png"]), st.integers(0, 2**31), st.integers(0, 999_999_999))
def test_compressed_image_round_trip(data: bytes, fmt: str, sec: int, nsec: int) -> None:
    msg = CompressedImage(timestamp=Timestamp(sec, nsec), frame_id="qbot2/camera", data=data, format=fmt)
    back = decode_compressed_image(msg.encode())
    assert (back.data, back.format, back.frame_id) == (data, fmt, "qbot2/camera")
    assert back.stamp_s == pytest.approx(sec + nsec * 1e-9)


def test_malformed_bytes_raise_wire_error() -> None:
    with pytest.raises(WireError):
        decode_fields(b"\x0a\x05ab")  # length 5, only 2 bytes
    with pytest.raises(WireError):
        decode_fields(b"\x0b")  # wire type 3 (groups) is not used by foxglove


def test_overlay_conversion() -> None:
    obs = TargetObservation(True, 1.0, 3.0, 320.0, 240.0, 25.0, 0.0, 1.234, 1.2, 0.0, 0.9)
    marks = [
        *target_annotations(obs),
        {"u_px": 10.0, "v_px": 20.0, "radius_px": 4.0},  # a circle without "kind" (the daemon's form)
        {"kind": "polygon", "points_px": [(0, 0), (10, 0), (10, 10)]},
        {"kind": "circle", "u_px": math.nan, "v_px": 1.0, "radius_px": 2.0},  # skipped
        {"kind": "points", "points_px": "junk"},  # skipped
    ]
    fields = decode_fields(image_annotations(1.0, marks).encode())
    circles = [decode_fields(bytes(c)) for c in fields[1] if isinstance(c, bytes)]  # ImageAnnotations.circles = 1
    assert [as_double(decode_fields(as_bytes(c, 2)), 1) for c in circles] == [320.0, 10.0]
    assert [as_double(c, 3) for c in circles] == [50.0, 8.0]  # diameter
    assert len(fields[2]) == 1  # one polygon
    texts = [as_str(decode_fields(t), 3) for t in fields[3] if isinstance(t, bytes)]
    assert texts == ["1.23 m"]
    missing = target_annotations(TargetObservation.missing(2.0, "no blob of target colour"))
    assert missing[0]["text"] == "no blob of target colour"
