"""The Kinect capture process: libfreenect's sync API in a child the daemon can kill and restart.

``freenect.sync_get_depth``/``sync_get_video`` block in C and are known to block forever on some
USB faults; in the daemon's own process such a call could only be abandoned with its thread, and
libfreenect with it.  Here they run in a process of their own that does nothing else: it writes
each RGB-D pair into the shared :class:`~qbotd.drivers.qbot2.frame_ring.FrameRing` (latest frame
wins, nothing queues), rings the doorbell pipe with the frame's seq, and beats the ring's
heartbeat around every call, so :class:`~qbotd.drivers.qbot2.kinect.KinectCamera` can tell a hung
call from a camera that is merely unplugged.

Run by :class:`KinectCamera` only, as ``python -m qbotd.drivers.qbot2.kinect_child --ring-fd N
--doorbell-fd M …`` with both descriptors inherited.  It dies with the daemon
(``PR_SET_PDEATHSIG``), exits 3 when the binding cannot be imported (the ring's message says what
to install), and on SIGTERM closes the device and exits 0.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import os
import signal
import struct
import sys
import threading
import time
from types import ModuleType
from typing import Any

import numpy as np

from qbotd.codecs.kinect import raw_to_mm
from qbotd.drivers.qbot2.frame_ring import FAILED, FAULT, OPENING, STARTING, FrameRing

INSTALL_HINT = (
    "the Kinect camera needs libfreenect's Python binding: install the system packages "
    "libfreenect-dev and libusb-1.0-0-dev (apt-get install libfreenect-dev libusb-1.0-0-dev), "
    "then pip install 'qbotd[kinect]' (PyPI freenect); or run with --camera none"
)
EXIT_UNAVAILABLE = 3
"""Exit code: the binding (or libfreenect) is not installed; not worth restarting."""
DOORBELL = struct.Struct("<q")
_PR_SET_PDEATHSIG = 1


def fakenect_active() -> bool:
    """True when libfreenect is replaced by fakenect through ``LD_PRELOAD``."""
    return "fakenect" in os.environ.get("LD_PRELOAD", "")


def import_freenect() -> ModuleType:
    """Import the ``freenect`` binding; ``ImportError`` whose message says what to install.

    Under fakenect the binding is imported with lazy symbol binding: Debian's fakenect lacks
    ``freenect_camera_to_world``, which ``libfreenect_sync`` references.
    """
    flags = sys.getdlopenflags()
    if fakenect_active():
        sys.setdlopenflags(os.RTLD_LAZY | os.RTLD_GLOBAL)
    try:
        import freenect
    except ImportError as exc:
        raise ImportError(f"{INSTALL_HINT} ({exc})") from None
    finally:
        sys.setdlopenflags(flags)
    module: ModuleType = freenect
    return module


def _die_with_parent(parent_pid: int) -> None:
    """SIGKILL this process when the daemon dies (a hung libfreenect call must not outlive it:
    it would hold the Kinect, and the restarted daemon could not open it)."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent_pid:  # the daemon died before prctl took effect
        os._exit(1)


class Capture:
    """The child's loop (one thread: libfreenect_sync runs its own USB thread underneath)."""

    def __init__(self, ring: FrameRing, doorbell_fd: int, args: argparse.Namespace) -> None:
        self.ring = ring
        self.doorbell_fd = doorbell_fd
        self.index: int = args.index
        self.depth_mode: str = args.depth_mode
        self.min_period_s = 1.0 / args.rate_hz if args.rate_hz < 30.0 else 0.0
        self.retry_s: float = args.retry_s
        self.stop = threading.Event()

    def _grab(self, fn: Any) -> tuple[np.ndarray[Any, Any], np.ndarray[Any, Any]] | None:
        depth_format = fn.DEPTH_REGISTERED if self.depth_mode == "registered" else fn.DEPTH_11BIT
        depth = fn.sync_get_depth(self.index, depth_format)
        if depth is None:
            return None
        self.ring.beat()
        video = fn.sync_get_video(self.index, fn.VIDEO_RGB)
        if video is None:
            return None
        return np.asarray(video[0], dtype=np.uint8), np.asarray(depth[0], dtype=np.uint16)

    def _ring_doorbell(self, seq: int) -> None:
        try:
            os.write(self.doorbell_fd, DOORBELL.pack(seq))
        except BlockingIOError:
            pass  # the daemon has not read the earlier ones: it will take the latest from the ring
        except BrokenPipeError:
            self.stop.set()  # the daemon is gone

    def run(self, fn: Any) -> None:
        seq = 0
        last_sent = 0.0
        while not self.stop.is_set():
            self.ring.beat()
            try:
                grabbed = self._grab(fn)
            except Exception as exc:  # the binding raises plain errors; keep retrying
                grabbed = None
                self.ring.set_state(FAULT, f"libfreenect error: {exc}")
            if grabbed is None:
                if self.ring.state != FAULT:
                    self.ring.set_state(FAULT, f"no Kinect at index {self.index} (unplugged or in use)")
                with contextlib.suppress(Exception):
                    fn.sync_stop()
                deadline = time.monotonic() + self.retry_s
                while not self.stop.is_set() and time.monotonic() < deadline:
                    self.ring.beat()
                    self.stop.wait(min(0.1, self.retry_s))
                continue
            rgb, depth = grabbed
            now = time.monotonic()
            if now - last_sent < self.min_period_s:
                continue
            last_sent = now
            if self.depth_mode == "raw11":
                depth = raw_to_mm(depth)
            self.ring.write(seq, rgb, depth, now)
            self._ring_doorbell(seq)
            seq += 1
        with contextlib.suppress(Exception):
            fn.sync_stop()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="qbotd-kinect-capture", description=__doc__)
    parser.add_argument("--ring-fd", type=int, required=True)
    parser.add_argument("--doorbell-fd", type=int, required=True)
    parser.add_argument("--parent-pid", type=int, required=True)
    parser.add_argument("--index", type=int, default=0)
    parser.add_argument("--depth-mode", choices=("registered", "raw11"), default="registered")
    parser.add_argument("--rate-hz", type=float, default=30.0)
    parser.add_argument("--retry-s", type=float, default=1.0)
    args = parser.parse_args(argv)
    _die_with_parent(args.parent_pid)
    ring = FrameRing.attach(args.ring_fd)
    ring.set_state(STARTING, "importing freenect")
    try:
        fn = import_freenect()
    except ImportError as exc:
        ring.set_state(FAILED, str(exc))
        return EXIT_UNAVAILABLE
    capture = Capture(ring, args.doorbell_fd, args)
    signal.signal(signal.SIGTERM, lambda *_: capture.stop.set())
    ring.set_state(OPENING, f"opening the Kinect at index {args.index}")
    capture.run(fn)
    return 0


if __name__ == "__main__":
    sys.exit(main())
