"""The shared-memory latest-frame ring between the Kinect capture process and the daemon."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from qbotd.drivers.qbot2.frame_ring import FAULT, SLOTS, STARTING, STREAMING, FrameRing

W, H = 64, 48


def _frame(value: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(value)
    return rng.integers(0, 256, (H, W, 3), dtype=np.uint8), rng.integers(0, 8000, (H, W), dtype=np.uint16)


def test_a_frame_written_in_another_process_reads_back_exactly() -> None:
    """The writer is a real child process that inherits the memfd, as the capture process does."""
    ring = FrameRing.create(W, H)
    try:
        writer = textwrap.dedent(
            f"""
            import numpy as np, sys
            from qbotd.drivers.qbot2.frame_ring import FrameRing, FAULT
            ring = FrameRing.attach({ring.fd})
            for seq in range(5):
                rng = np.random.default_rng(seq)
                ring.write(seq, rng.integers(0, 256, ({H}, {W}, 3), dtype=np.uint8),
                           rng.integers(0, 8000, ({H}, {W}), dtype=np.uint16), 100.0 + seq)
            """
        )
        subprocess.run([sys.executable, "-c", writer], check=True, timeout=60, pass_fds=(ring.fd,))
        assert ring.latest == 4 and ring.state == STREAMING and ring.heartbeat_s is not None
        frame = ring.read(4)
        assert frame is not None and frame.seq == 4 and frame.stamp_s == pytest.approx(104.0)
        rgb, depth = _frame(4)
        assert np.array_equal(frame.rgb, rgb) and np.array_equal(frame.depth_mm, depth)
        assert frame.depth_mm.dtype == np.uint16 and frame.rgb.flags.owndata  # a copy, not a view
        assert ring.read(4 - SLOTS) is None  # its slot now holds frame 4: never returned as frame 1
        assert ring.read(3) is not None and ring.read(2) is not None
    finally:
        ring.close()


def test_a_slot_being_rewritten_is_never_returned() -> None:
    ring = FrameRing.create(W, H)
    try:
        rgb, depth = _frame(0)
        ring.write(0, rgb, depth, 1.0)
        # the writer has begun frame SLOTS in slot 0 (begin set, end not yet): frame 0 is gone
        from qbotd.drivers.qbot2 import frame_ring as fr

        off = ring._slots[0][0]
        fr._SLOT_HEADER.pack_into(ring._mm, off, SLOTS, -1, 0)
        assert ring.read(0) is None and ring.read(SLOTS) is None
        ring.write(SLOTS, *_frame(SLOTS), 2.0)
        got = ring.read(SLOTS)
        assert got is not None and np.array_equal(got.rgb, _frame(SLOTS)[0])
    finally:
        ring.close()


def test_state_message_and_reset() -> None:
    ring = FrameRing.create(W, H)
    try:
        assert ring.latest == -1 and ring.state == STARTING and ring.heartbeat_s is None
        ring.set_state(FAULT, "no Kinect at index 0 (unplugged or in use)")
        assert ring.state == FAULT and ring.message == "no Kinect at index 0 (unplugged or in use)"
        ring.set_state(FAULT, "x" * 2000)  # truncated to the field, not overflowing into the slots
        assert ring.message == "x" * 512
        ring.write(0, *_frame(0), 1.0)
        assert ring.message == "" and ring.state == STREAMING
        ring.reset()
        assert ring.latest == -1 and ring.read(0) is None and ring.state == STARTING
    finally:
        ring.close()


def test_wrong_shapes_and_foreign_descriptors_are_refused() -> None:
    ring = FrameRing.create(W, H)
    try:
        with pytest.raises(ValueError, match="ring holds 64×48"):
            ring.write(0, np.zeros((H, W + 1, 3), np.uint8), np.zeros((H, W + 1), np.uint16), 1.0)
    finally:
        ring.close()
    fd = os.memfd_create("not-a-ring")
    try:
        os.write(fd, b"\0" * 100)
        with pytest.raises(ValueError, match="not a frame ring"):
            FrameRing.attach(fd)
    finally:
        os.close(fd)
