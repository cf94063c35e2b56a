"""The Kinect v1 behind :class:`qbotd.drivers.contracts.Camera`, captured in a child process.

libfreenect's sync API (``freenect.sync_get_depth`` / ``sync_get_video``) runs in
:mod:`qbotd.drivers.qbot2.kinect_child`, a process of its own, because it is known to block forever
on some USB faults: in the daemon's process that could only be abandoned, never recovered.  The
child writes each RGB-D pair into a shared-memory :class:`~qbotd.drivers.qbot2.frame_ring.FrameRing`
(latest frame wins, nothing queues) and rings a doorbell pipe; a reader thread here copies the
newest frame out and hands it to the event loop through a latest-value slot, so the daemon always
gets the newest frame, never a backlog.  640×480 RGB; depth registered to the RGB image in mm
(``DEPTH_REGISTERED``; 0 = no reading), at up to 30 Hz (``rate_hz`` below 30 drops frames).

Faults: ``read_frame`` raises :class:`CameraFault` when no frame arrives within
``frame_timeout_s`` (0.5 s), and the daemon stops the wheels on it and reports it.  A supervisor
task then watches the child: one that delivered no frame for ``hang_timeout_s`` (twice the frame
timeout) and whose heartbeat is as old — stuck inside a libfreenect call, or stopped — is killed
(SIGKILL) and a new one started; one that died (a crash in libfreenect) is started again too,
after a backoff that doubles from ``retry_s`` to ``MAX_BACKOFF_S`` while no frame arrives.  A child
that is alive but finds no Kinect (unplugged: the sync API returns ``None``) keeps retrying every
``retry_s`` by itself and reports why in ``info()``.  Frames resume by themselves; their ``seq``
keeps counting across restarts.  The child dies with the daemon (``PR_SET_PDEATHSIG``).

fakenect: Debian's fakenect (libfreenect 0.5.x) serves only 11-bit depth — asking it for
``DEPTH_REGISTERED`` aborts the process — and lacks ``freenect_camera_to_world``, a symbol
``libfreenect_sync`` references.  With ``LD_PRELOAD`` naming fakenect (the child inherits the
environment), ``depth_mode="auto"`` requests 11-bit depth and the child converts it with
:mod:`qbotd.codecs.kinect`, and the binding is imported with lazy symbol binding.  On a real
Kinect "auto" means registered depth.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import select
import signal
import subprocess
import sys
import threading
import time
from typing import Literal

from qbotd.core.camera import CameraIntrinsics
from qbotd.core.errors import QbotdError
from qbotd.core.logsetup import get_logger
from qbotd.core.robot import RgbdFrame
from qbotd.drivers.qbot2.frame_ring import FAILED, FAULT, STARTING, FrameRing, RingFrame
from qbotd.drivers.qbot2.kinect_child import DOORBELL, EXIT_UNAVAILABLE, INSTALL_HINT, fakenect_active

__all__ = ["CameraFault", "INSTALL_HINT", "KinectCamera", "KinectUnavailable", "fakenect_active"]

DepthMode = Literal["auto", "registered", "raw11"]

KINECT_WIDTH_PX, KINECT_HEIGHT_PX = 640, 480
MAX_BACKOFF_S = 10.0
"""The longest wait between restarts of a capture process that keeps hanging or dying."""
CHILD_START_TIMEOUT_S = 30.0
"""How long ``start()`` waits for the child to import the binding (a loaded robot is slow)."""
SUPERVISE_PERIOD_S = 0.05
STOP_GRACE_S = 0.5
"""SIGTERM, then SIGKILL after this: a child stuck in libfreenect never runs its handler."""


class KinectUnavailable(QbotdError, OSError):
    """The freenect module (or libfreenect) is not installed; the message says what to install.

    An ``OSError`` like a missing shared library, so ``qbotd run`` reports it in one line.
    """


class CameraFault(QbotdError, RuntimeError):
    """The camera delivered no frame in time or is unplugged; the driver keeps retrying."""


class KinectCamera:
    """A Kinect v1; ``start()`` launches the capture process, ``close()`` ends it."""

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
        hang_timeout_s: float | None = None,
    ) -> None:
        if (intrinsics.width_px, intrinsics.height_px) != (KINECT_WIDTH_PX, KINECT_HEIGHT_PX):
            raise ValueError(
                f"the Kinect streams {KINECT_WIDTH_PX}×{KINECT_HEIGHT_PX}; camera.width_px/height_px "
                f"are {intrinsics.width_px}×{intrinsics.height_px}"
            )
        self._intrinsics = intrinsics
        self._index = device_index
        self._rate_hz = rate_hz
        self._timeout_s = frame_timeout_s
        self._first_timeout_s = max(first_frame_timeout_s, frame_timeout_s)
        """Until the first frame: a Kinect takes a second or more to start streaming after
        ``sync`` opens it, and that is not a fault."""
        self._hang_timeout_s = hang_timeout_s if hang_timeout_s is not None else 2.0 * frame_timeout_s
        self._depth_mode: DepthMode = depth_mode
        self._retry_s = retry_s
        self._started = False
        self._ring: FrameRing | None = None
        self._doorbell: tuple[int, int] | None = None  # (read, write); one pipe for every child
        self._child: subprocess.Popen[bytes] | None = None
        self._dead: list[subprocess.Popen[bytes]] = []  # killed, not yet reaped
        self._child_started_s = 0.0
        self._child_frames = 0
        self._backoff_s = retry_s
        self._respawn_at_s: float | None = None
        self._reader: threading.Thread | None = None
        self._supervisor: asyncio.Task[None] | None = None
        self._stop = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._latest: RgbdFrame | None = None
        self._last_frame_s = 0.0
        self._next_seq = 0
        self._returned_seq = -1
        self._new_frame = asyncio.Event()
        self._fault = ""
        self._frames = 0
        self._faults = 0
        self._restarts = 0
        self._hangs = 0
        self._status = "stopped"
        self._log = get_logger("qbot2.kinect")

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self._intrinsics

    @property
    def depth_mode(self) -> DepthMode:
        """The resolved mode ("registered" or "raw11") once started."""
        return self._depth_mode

    @property
    def capture_pid(self) -> int | None:
        """The capture process's pid (``None`` between a kill and the restart)."""
        child = self._child
        return child.pid if child is not None and child.poll() is None else None

    async def start(self) -> None:
        """Start the capture process and wait until it has imported the binding
        (:class:`KinectUnavailable` when it cannot)."""
        if self._started:
            return
        if self._depth_mode == "auto":
            self._depth_mode = "raw11" if fakenect_active() else "registered"
        self._loop = asyncio.get_running_loop()
        self._ring = FrameRing.create(KINECT_WIDTH_PX, KINECT_HEIGHT_PX)
        self._doorbell = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
        self._stop.clear()
        self._status = "starting"
        try:
            self._spawn()
            await self._wait_child_ready()
        except BaseException:
            await self._teardown()
            raise
        self._started = True
        self._reader = threading.Thread(target=self._read_loop, name="kinect-reader", daemon=True)
        self._reader.start()
        self._supervisor = asyncio.create_task(self._supervise(), name="kinect-supervisor")
        self._log.info("kinect_start", index=self._index, depth_mode=self._depth_mode, fakenect=fakenect_active(),
                       capture_pid=self.capture_pid)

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
            if not self._started:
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
            "capture_pid": self.capture_pid,
            "capture_restarts": self._restarts,
            "capture_hangs": self._hangs,
        }

    async def close(self) -> None:
        """Stop capturing: the supervisor, the capture process (SIGTERM, then SIGKILL), the reader."""
        if not self._started:
            return
        self._started = False
        if self._supervisor is not None:
            self._supervisor.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._supervisor
            self._supervisor = None
        await self._teardown()
        self._status = "stopped"

    # ------------------------------------------------------------------ the capture process

    def _spawn(self) -> None:
        """Start a capture process (on the loop's thread: ``PR_SET_PDEATHSIG`` follows the thread
        that forked, and this one lives as long as the daemon)."""
        assert self._ring is not None and self._doorbell is not None
        self._ring.reset()
        write_fd = self._doorbell[1]
        argv = [
            sys.executable, "-m", "qbotd.drivers.qbot2.kinect_child",
            "--ring-fd", str(self._ring.fd), "--doorbell-fd", str(write_fd), "--parent-pid", str(os.getpid()),
            "--index", str(self._index), "--depth-mode", self._depth_mode,
            "--rate-hz", repr(self._rate_hz), "--retry-s", repr(self._retry_s),
        ]
        self._child = subprocess.Popen(argv, stdin=subprocess.DEVNULL, pass_fds=(self._ring.fd, write_fd))
        self._child_started_s = time.monotonic()
        self._child_frames = 0
        self._respawn_at_s = None

    async def _wait_child_ready(self) -> None:
        assert self._ring is not None and self._child is not None
        deadline = time.monotonic() + CHILD_START_TIMEOUT_S
        while self._ring.state == STARTING and self._child.poll() is None:
            if time.monotonic() > deadline:
                raise KinectUnavailable(f"the Kinect capture process did not start within {CHILD_START_TIMEOUT_S:g} s")
            await asyncio.sleep(0.02)
        code = self._child.poll()
        if self._ring.state == FAILED or code == EXIT_UNAVAILABLE:
            raise KinectUnavailable(self._ring.message or INSTALL_HINT)
        if code is not None:
            raise KinectUnavailable(f"the Kinect capture process exited at start ({_exit_text(code)})")

    def _kill_child(self, sig: int = signal.SIGKILL) -> None:
        child = self._child
        if child is None or child.poll() is not None:
            return
        with contextlib.suppress(ProcessLookupError):
            os.kill(child.pid, sig)

    async def _end_child(self) -> None:
        """SIGTERM, a grace period, then SIGKILL; reaped."""
        child = self._child
        if child is None:
            return
        self._kill_child(signal.SIGTERM)
        deadline = time.monotonic() + STOP_GRACE_S
        while child.poll() is None and time.monotonic() < deadline:
            await asyncio.sleep(0.01)
        self._kill_child(signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):  # a process in uninterruptible sleep: left
            await asyncio.to_thread(child.wait, 2.0)

    async def _teardown(self) -> None:
        self._stop.set()
        await self._end_child()
        for child in self._dead:  # killed earlier, reaped now if they have gone at last
            child.poll()
        self._dead.clear()
        if self._reader is not None:
            await asyncio.to_thread(self._reader.join, 1.0)
            self._reader = None
        if self._doorbell is not None:
            for fd in self._doorbell:
                os.close(fd)
            self._doorbell = None
        if self._ring is not None:
            self._ring.close()
            self._ring = None

    async def _supervise(self) -> None:
        """Restart a capture process that hangs or dies; report the child's own faults."""
        while True:
            await asyncio.sleep(SUPERVISE_PERIOD_S)
            self._dead = [child for child in self._dead if child.poll() is None]
            self._check_child(time.monotonic())
            if self._respawn_at_s is not None and time.monotonic() >= self._respawn_at_s:
                if self._child is not None and self._child.poll() is None:
                    self._dead.append(self._child)  # not gone yet (uninterruptible sleep in USB): reaped later
                self._spawn()
                self._restarts += 1
                self._log.info("kinect_capture_restarted", capture_pid=self.capture_pid, restarts=self._restarts)

    def _check_child(self, now: float) -> None:
        ring, child = self._ring, self._child
        if ring is None or child is None or self._respawn_at_s is not None:
            return
        code = child.poll()
        if code is not None:
            reason = f"the capture process exited ({_exit_text(code)})"
            if ring.message:
                reason += f": {ring.message}"
            self._schedule_respawn(now, reason)
            return
        since_frame = now - max(self._last_frame_s, self._child_started_s)
        allowance = self._hang_timeout_s if self._child_frames else max(self._hang_timeout_s, self._first_timeout_s)
        heartbeat = ring.heartbeat_s
        beat_age = now - (heartbeat if heartbeat is not None else self._child_started_s)
        if since_frame > allowance and beat_age > allowance:
            self._hangs += 1
            self._kill_child()
            self._schedule_respawn(now, f"the capture process hung (no frame and no heartbeat for {beat_age:.1f} s): killed")
            return
        if ring.state == FAULT and ring.message != self._fault and since_frame > self._timeout_s:
            self._report_fault(ring.message)

    def _schedule_respawn(self, now: float, reason: str) -> None:
        self._report_fault(reason)
        self._status = "restarting"
        self._respawn_at_s = now + self._backoff_s
        self._backoff_s = min(2.0 * self._backoff_s, MAX_BACKOFF_S)

    def _report_fault(self, message: str) -> None:
        if message != self._fault:
            self._log.warning("kinect_fault", error=message, retry_s=self._retry_s)
        self._fault = message
        self._faults += 1
        if self._status != "restarting":
            self._status = "fault"

    # ------------------------------------------------------------------ the reader thread

    def _read_loop(self) -> None:
        """Wait for the doorbell, copy the newest frame out of the ring, hand it to the loop.
        Never blocks anywhere but the pipe (with a timeout), so it always ends with ``close()``."""
        assert self._ring is not None and self._doorbell is not None and self._loop is not None
        ring, read_fd = self._ring, self._doorbell[0]
        poller = select.poll()
        poller.register(read_fd, select.POLLIN)
        while not self._stop.is_set():
            if not poller.poll(100):
                continue
            try:
                data = os.read(read_fd, 64 * DOORBELL.size)
            except BlockingIOError:
                continue
            usable = len(data) - len(data) % DOORBELL.size
            if not usable:
                continue
            (seq,) = DOORBELL.unpack_from(data, usable - DOORBELL.size)
            frame = ring.read(seq)
            if frame is None:
                continue  # overwritten while we were late: the next doorbell brings a newer one
            try:
                self._loop.call_soon_threadsafe(self._publish_ring_frame, frame)
            except RuntimeError:  # the loop is closed: nobody is listening any more
                return

    def _publish_ring_frame(self, frame: RingFrame) -> None:
        if frame.stamp_s <= self._last_frame_s:
            return  # a frame of a process we already replaced, or no newer than the last
        self._child_frames += 1
        self._publish(RgbdFrame(rgb=frame.rgb, depth_mm=frame.depth_mm, stamp_s=frame.stamp_s,
                                seq=self._next_seq, intrinsics=self._intrinsics))
        self._next_seq += 1

    def _publish(self, frame: RgbdFrame) -> None:
        if self._fault:
            self._log.info("kinect_recovered", after_faults=self._faults, restarts=self._restarts)
        self._fault = ""
        self._status = "streaming"
        self._backoff_s = self._retry_s
        self._frames += 1
        self._last_frame_s = frame.stamp_s
        self._latest = frame
        self._new_frame.set()


def _exit_text(code: int) -> str:
    return f"signal {signal.Signals(-code).name}" if code < 0 else f"exit code {code}"
