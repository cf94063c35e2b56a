"""The Kinect v1 behind :class:`qbotd.drivers.contracts.Camera`, through libfreenect's sync API.

A worker thread calls ``freenect.sync_get_depth`` / ``sync_get_video`` (both block in C with the GIL
released) and hands each RGB-D pair to the event loop through a latest-value slot: the daemon always
gets the newest frame, never a backlog.  640×480 RGB; depth registered to the RGB image in mm
(``DEPTH_REGISTERED``; 0 = no reading), at up to 30 Hz (``rate_hz`` below 30 drops frames).

Faults: ``read_frame`` raises :class:`CameraFault` when no frame arrives within
``frame_timeout_s`` (0.5 s) or the device is gone (the sync API returns ``None``); the worker keeps
retrying every ``retry_s`` (``sync_stop`` then re-open), so frames resume by themselves once the
Kinect is back.  The daemon stops the wheels on the exception and reports it.

fakenect: Debian's fakenect (libfreenect 0.5.x) serves only 11-bit depth — asking it for
``DEPTH_REGISTERED`` aborts the process — and lacks ``freenect_camera_to_world``, a symbol
``libfreenect_sync`` references.  With ``LD_PRELOAD`` naming fakenect, ``depth_mode="auto"``
requests 11-bit depth and converts it with :mod:`qbotd.codecs.kinect`, and the binding is
imported with lazy symbol binding.  On a real Kinect "auto" means registered depth.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import sys
import threading
import time
from types import ModuleType
from typing import Any, Literal

import numpy as np

from qbotd.codecs.kinect import raw_to_mm
from qbotd.core.camera import CameraIntrinsics
from qbotd.core.errors import QbotdError
from qbotd.core.logsetup import get_logger
from qbotd.core.robot import RgbdFrame

DepthMode = Literal["auto", "registered", "raw11"]

INSTALL_HINT = (
    "the Kinect camera needs libfreenect's Python binding: install the system packages "
    "libfreenect-dev and libusb-1.0-0-dev (apt-get install libfreenect-dev libusb-1.0-0-dev), "
    "then pip install 'qbotd[kinect]' (PyPI freenect); or run with --camera none"
)
KINECT_WIDTH_PX, KINECT_HEIGHT_PX = 640, 480


class KinectUnavailable(QbotdError, OSError):
    """The freenect module (or libfreenect) is not installed; the message says what to install.

    An ``OSError`` like a missing shared library, so ``qbotd run`` reports it in one line.
    """


class CameraFault(QbotdError, RuntimeError):
    """The camera delivered no frame in time or is unplugged; the driver keeps retrying."""


def fakenect_active() -> bool:
    """True when libfreenect is replaced by fakenect through ``LD_PRELOAD``."""
    return "fakenect" in os.environ.get("LD_PRELOAD", "")


def import_freenect() -> ModuleType:
    """Import the ``freenect`` binding or raise :class:`KinectUnavailable` naming what to install."""
    flags = sys.getdlopenflags()
    if fakenect_active():
        sys.setdlopenflags(os.RTLD_LAZY | os.RTLD_GLOBAL)
    try:
        import freenect
    except ImportError as exc:
        raise KinectUnavailable(f"{INSTALL_HINT} ({exc})") from None
    finally:
        sys.setdlopenflags(flags)
    module: ModuleType = freenect
    return module


class KinectCamera:
    """A Kinect v1; ``start()`` launches the capture thread, ``close()`` ends it."""

    def __init__(
        self,
        intrinsics: CameraIntrinsics = CameraIntrinsics(),
        *,
        device_index: int = 0,
        rate_hz: float = 30.0,
        frame_timeout_s: float = 0.5,
        first_frame_timeout_s: float = 5.0,
        depth_mode: DepthMode = "auto",
        retry_s: float = 1.0,
    ) -> None:
        if (intrinsics.width_px, intrinsics.height_px) != (KINECT_WIDTH_PX, KINECT_HEIGHT_PX):
            raise ValueError(
                f"the Kinect streams {KINECT_WIDTH_PX}×{KINECT_HEIGHT_PX}; camera.width_px/height_px "
                f"are {intrinsics.width_px}×{intrinsics.height_px}"
            )
        self._intrinsics = intrinsics
        self._index = device_index
        self._min_period_s = 1.0 / rate_hz if rate_hz < 30.0 else 0.0
        self._timeout_s = frame_timeout_s
        self._first_timeout_s = max(first_frame_timeout_s, frame_timeout_s)
        """Until the first frame: a Kinect takes a second or more to start streaming after
        ``sync`` opens it, and that is not a fault."""
        self._depth_mode: DepthMode = depth_mode
        self._retry_s = retry_s
        self._freenect: ModuleType | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._latest: RgbdFrame | None = None
        self._returned_seq = -1
        self._new_frame = asyncio.Event()
        self._fault = ""
        self._frames = 0
        self._faults = 0
        self._status = "stopped"
        self._log = get_logger("qbot2.kinect")

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self._intrinsics

    @property
    def depth_mode(self) -> DepthMode:
        """The resolved mode ("registered" or "raw11") once started."""
        return self._depth_mode

    async def start(self) -> None:
        """Import freenect (raising :class:`KinectUnavailable`) and start capturing."""
        if self._thread is not None:
            return
        self._freenect = import_freenect()
        if self._depth_mode == "auto":
            self._depth_mode = "raw11" if fakenect_active() else "registered"
        self._loop = asyncio.get_running_loop()
        self._stop.clear()
        self._status = "starting"
        self._thread = threading.Thread(target=self._capture, name="kinect", daemon=True)
        self._thread.start()
        self._log.info("kinect_start", index=self._index, depth_mode=self._depth_mode, fakenect=fakenect_active())

    async def read_frame(self) -> RgbdFrame:
        """The next frame not yet returned; :class:`CameraFault` after ``frame_timeout_s`` without
        (``first_frame_timeout_s`` until the camera's first frame)."""
        loop = asyncio.get_running_loop()
        timeout_s = self._timeout_s if self._frames else self._first_timeout_s
        deadline = loop.time() + timeout_s
        while True:
            latest = self._latest
            if latest is not None and latest.seq > self._returned_seq:
                self._returned_seq = latest.seq
                return latest
            if self._thread is None:
                raise CameraFault("the Kinect is not started")
            remaining = deadline - loop.time()
            if remaining <= 0.0:
                detail = f": {self._fault}" if self._fault else ""
                raise CameraFault(f"no frame from the Kinect (index {self._index}) for {timeout_s:g} s{detail}")
            self._new_frame.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._new_frame.wait(), remaining)

    def info(self) -> dict[str, object]:
        return {
            "model": "Kinect v1",
            "status": self._status,
            "fault": self._fault,
            "frames": self._frames,
            "faults": self._faults,
            "depth_mode": self._depth_mode,
            "device_index": self._index,
        }

    async def close(self) -> None:
        """Stop capturing.  A thread stuck inside libfreenect is left to die with the process."""
        thread, self._thread = self._thread, None
        if thread is None:
            return
        self._stop.set()
        await asyncio.to_thread(thread.join, 0.2)
        if not thread.is_alive() and self._freenect is not None:
            await asyncio.to_thread(self._freenect.sync_stop)
        self._status = "stopped"

    # ------------------------------------------------------------------ the capture thread

    def _report_fault(self, message: str) -> None:
        if message != self._fault:
            self._log.warning("kinect_fault", error=message, retry_s=self._retry_s)
        self._fault = message
        self._faults += 1
        self._status = "fault"

    def _grab(self, fn: Any) -> tuple[np.ndarray[Any, Any], np.ndarray[Any, Any]] | None:
        depth_format = fn.DEPTH_REGISTERED if self._depth_mode == "registered" else fn.DEPTH_11BIT
        depth = fn.sync_get_depth(self._index, depth_format)
        if depth is None:
            return None
        video = fn.sync_get_video(self._index, fn.VIDEO_RGB)
        if video is None:
            return None
        return np.array(video[0], dtype=np.uint8, copy=True), np.array(depth[0], dtype=np.uint16, copy=True)

    def _capture(self) -> None:
        fn = self._freenect
        assert fn is not None and self._loop is not None
        seq = 0
        last_sent = 0.0
        while not self._stop.is_set():
            try:
                grabbed = self._grab(fn)
            except Exception as exc:  # the binding raises plain errors; keep retrying
                grabbed = None
                self._report_fault(f"libfreenect error: {exc}")
            if grabbed is None:
                if not self._fault:
                    self._report_fault(f"no Kinect at index {self._index} (unplugged or in use)")
                with contextlib.suppress(Exception):
                    fn.sync_stop()
                self._stop.wait(self._retry_s)
                continue
            rgb, depth = grabbed
            now = time.monotonic()
            if now - last_sent < self._min_period_s:
                continue
            last_sent = now
            if self._depth_mode == "raw11":
                depth = raw_to_mm(depth)
            frame = RgbdFrame(rgb=rgb, depth_mm=depth, stamp_s=now, seq=seq, intrinsics=self._intrinsics)
            seq += 1
            try:
                self._loop.call_soon_threadsafe(self._publish, frame)
            except RuntimeError:  # the loop is closed: nobody is listening any more
                return

    def _publish(self, frame: RgbdFrame) -> None:
        if self._fault:
            self._log.info("kinect_recovered", after_faults=self._faults)
        self._fault = ""
        self._status = "streaming"
        self._frames += 1
        self._latest = frame
        self._new_frame.set()
