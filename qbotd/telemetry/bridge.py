"""The producer/writer split shared by the MCAP recorder and the live Foxglove server.

The producer (the daemon's control loop, the simulator) calls ``record``/``record_image``; those
only append to a bounded deque (drop-oldest) or fill a per-topic latest-value image slot, so
their cost is a few microseconds and never depends on disk, compression or network (measured by
``qbotd bench record``).  One writer thread per sink drains the buffer every ``poll_s``,
converts payloads to Foxglove messages, encodes images (JPEG/PNG via OpenCV) and logs them on the
sink's own ``foxglove.Context``, to which the concrete sink attaches its output (an MCAP file, a
WebSocket server).  Everything dropped is counted in :meth:`ThreadedFoxgloveSink.stats`.
"""

from __future__ import annotations

import atexit
import collections
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import foxglove
import numpy as np
import numpy.typing as npt
from foxglove.channels import (
    CompressedImageChannel,
    FrameTransformChannel,
    ImageAnnotationsChannel,
    LogChannel,
    PoseInFrameChannel,
    SceneUpdateChannel,
)

from qbotd.telemetry import sink
from qbotd.telemetry.convert import (
    ImageFormat,
    compressed_image,
    encode_depth,
    encode_rgb,
    image_annotations,
    log_message,
    pose_messages,
    stamp_ns,
)
from qbotd.telemetry.scene3d import SCENE_TOPIC, WorldView
from qbotd.telemetry.schemas import encode_json, schema_for


@dataclass(frozen=True, slots=True)
class ImageSettings:
    """How camera frames are kept: at most ``rate_hz`` per topic (run's clock; 0 = none), as JPEG
    (``jpeg_quality``) or lossless PNG (replayable), plus the depth image as 16-bit PNG."""

    rate_hz: float = 2.0
    format: ImageFormat = "jpeg"
    jpeg_quality: int = 90
    depth: bool = True


@dataclass(slots=True)
class SinkStats:
    """Counters of one sink (read with :meth:`ThreadedFoxgloveSink.stats`)."""

    accepted: int = 0
    written: int = 0
    dropped_queue: int = 0
    """Records pushed out of the full buffer before the writer got to them (drop-oldest)."""
    dropped_images: int = 0
    """Frames replaced in their slot before the writer encoded them (latest-value)."""
    skipped_images: int = 0
    """Frames skipped by the reduced image rate."""
    dropped_full: int = 0
    """Messages not written because the size cap was reached in stop mode."""
    errors: int = 0
    last_error: str = ""
    bytes_logged: int = 0
    files: list[str] = field(default_factory=list)
    disk_full: bool = False
    """Recording stopped because the disk (nearly) filled up."""
    summary_missing: str = ""
    """A file closed without its summary/footer (the writer failed mid-write), else ""."""


@dataclass(frozen=True, slots=True)
class _Frame:
    topic: str
    stamp_s: float
    rgb: npt.NDArray[np.uint8]
    depth_mm: npt.NDArray[np.uint16] | None
    annotations: tuple[Mapping[str, Any], ...]


class ThreadedFoxgloveSink:
    """A ``TelemetrySink`` that converts and logs on a writer thread (see module doc).

    Subclasses attach an output to ``self.context`` before calling :meth:`_start`, and may override
    :meth:`_before_log` (size caps), :meth:`_tick` (periodic flush) and :meth:`_close_output`.
    """

    def __init__(
        self,
        *,
        name: str,
        images: ImageSettings = ImageSettings(),
        queue_size: int = 10_000,
        poll_s: float = 0.02,
        encircle_radius_m: float | None = None,
        scene_rate_hz: float = 10.0,
    ) -> None:
        self.context = foxglove.Context()
        self.images = images
        self._name = name
        self._queue: collections.deque[tuple[str, float, dict[str, Any]]] = collections.deque(maxlen=queue_size)
        self._queue_size = queue_size
        self._frames: dict[str, _Frame] = {}
        self._frames_lock = threading.Lock()
        self._next_image_s: dict[str, float] = {}
        self._stats = SinkStats()
        self._stats_lock = threading.Lock()
        self._poll_s = poll_s
        self._stop = threading.Event()
        self._closed = False
        self._thread: threading.Thread | None = None
        self._channels: dict[str, Any] = {}
        self._view = WorldView(encircle_radius_m, scene_rate_hz) if scene_rate_hz > 0 else None
        self.latest_stamp_s = 0.0

    # ---- producer side -------------------------------------------------------------------
    def record(self, topic: str, stamp_s: float, payload: Mapping[str, Any]) -> None:
        """Queue one record; O(1), never blocks, never raises."""
        if self._closed:
            return
        try:
            item = (topic, float(stamp_s), dict(payload))
        except Exception:  # noqa: BLE001 - a sink never raises into the control loop
            self._count_error("bad payload")
            return
        if len(self._queue) >= self._queue_size:
            with self._stats_lock:
                self._stats.dropped_queue += 1
        self._queue.append(item)

    def record_image(
        self,
        topic: str,
        stamp_s: float,
        rgb: npt.NDArray[np.uint8],
        annotations: Sequence[Mapping[str, Any]] = (),
        depth_mm: npt.NDArray[np.uint16] | None = None,
    ) -> None:
        """Keep a copy of the frame if the reduced image rate allows it (latest value per topic)."""
        if self._closed or self.images.rate_hz <= 0:
            return
        try:
            if rgb.ndim != 3 or rgb.shape[2] != 3 or (depth_mm is not None and depth_mm.shape != rgb.shape[:2]):
                raise ValueError(f"expected H×W×3 RGB (and H×W depth), got {rgb.shape}")
            due = self._next_image_s.get(topic, -float("inf"))
            period_s = 1.0 / self.images.rate_hz
            # 1 % slack so 30 Hz frames decimate evenly despite float stamps; a clock that jumps
            # back by more than two periods (a new run on the same sink) starts over
            if due - 0.01 * period_s > stamp_s >= due - 2.0 * period_s:
                with self._stats_lock:
                    self._stats.skipped_images += 1
                return
            self._next_image_s[topic] = stamp_s + period_s
            frame = _Frame(
                topic,
                float(stamp_s),
                np.array(rgb, dtype=np.uint8, copy=True),
                np.array(depth_mm, dtype=np.uint16, copy=True) if depth_mm is not None and self.images.depth else None,
                tuple(dict(a) for a in annotations),
            )
        except Exception:  # noqa: BLE001
            self._count_error("bad image")
            return
        with self._frames_lock:
            replaced = self._frames.get(topic) is not None
            self._frames[topic] = frame
        if replaced:
            with self._stats_lock:
                self._stats.dropped_images += 1

    def close(self) -> None:
        """Write what is queued, close the output (MCAP summary), stop the thread.  Idempotent."""
        if self._closed:
            return
        self._closed = True
        atexit.unregister(self.close)
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=30.0)

    def stats(self) -> SinkStats:
        with self._stats_lock:
            s = self._stats
            return SinkStats(
                s.accepted, s.written, s.dropped_queue, s.dropped_images, s.skipped_images,
                s.dropped_full, s.errors, s.last_error, s.bytes_logged, list(s.files), s.disk_full, s.summary_missing,
            )

    def pending(self) -> int:
        """Records and frames not yet handed to the output."""
        with self._frames_lock:
            return len(self._queue) + len(self._frames)

    # ---- writer side -----------------------------------------------------------------------
    def _start(self) -> None:
        self._thread = threading.Thread(target=self._run, name=f"telemetry-{self._name}", daemon=True)
        self._thread.start()
        atexit.register(self.close)  # a producer that forgets close() still gets a summary

    def _run(self) -> None:
        try:
            while True:
                stopping = self._stop.wait(self._poll_s)
                self._drain()
                self._safely(self._tick)  # a failing flush (a full disk) must not end the thread
                if stopping:
                    self._drain()
                    break
        finally:
            try:
                self._close_output()
            except Exception as exc:  # noqa: BLE001
                self._count_error(f"close: {exc}")

    def _drain(self) -> None:
        queue = self._queue
        while queue:
            topic, stamp_s, payload = queue.popleft()
            self._safely(self._write_record, topic, stamp_s, payload)
        with self._frames_lock:
            frames, self._frames = self._frames, {}
        for frame in sorted(frames.values(), key=lambda f: f.stamp_s):
            self._safely(self._write_frame, frame)

    def _safely(self, fn: Any, *args: Any) -> None:
        try:
            fn(*args)
        except Exception as exc:  # noqa: BLE001 - keep writing the rest
            self._count_error(f"{type(exc).__name__}: {exc}")

    def _count_error(self, message: str) -> None:
        with self._stats_lock:
            self._stats.errors += 1
            self._stats.last_error = message

    def _channel(self, topic: str, kind: Any) -> Any:
        channel = self._channels.get(topic)
        if channel is None:
            if kind is None:
                channel = foxglove.Channel(topic, schema=schema_for(topic), context=self.context)
            else:
                channel = kind(topic, context=self.context)
            self._channels[topic] = channel
        return channel

    def _log(self, topic: str, kind: Any, message: Any, stamp_s: float, size: int) -> None:
        if not self._before_log(size):
            with self._stats_lock:
                self._stats.dropped_full += 1
            return
        self._channel(topic, kind).log(message, log_time=stamp_ns(stamp_s))
        with self._stats_lock:
            self._stats.written += 1
            self._stats.bytes_logged += size

    def _write_record(self, topic: str, stamp_s: float, payload: dict[str, Any]) -> None:
        with self._stats_lock:
            self._stats.accepted += 1
        self.latest_stamp_s = max(self.latest_stamp_s, stamp_s)
        suffix = topic.rsplit("/", 1)[-1]
        owner = topic.strip("/").split("/", 1)[0]
        if suffix == sink.POSE and owner != "world":
            pose, transform = pose_messages(owner, stamp_s, payload)
            self._log(topic, PoseInFrameChannel, pose, stamp_s, 80)
            self._log(f"/{owner}/tf", FrameTransformChannel, transform, stamp_s, 100)
        elif suffix == sink.LOG:
            msg = log_message(stamp_s, payload)
            self._log(topic, LogChannel, msg, stamp_s, 64 + len(str(payload)))
        else:
            data = encode_json(payload)
            self._log(topic, None, data, stamp_s, len(data))
        if self._view is not None:
            self._view.observe(topic, payload)
            if self._view.due(stamp_s):
                update = self._view.build(stamp_s)
                self._log(SCENE_TOPIC, SceneUpdateChannel, update, stamp_s, 2000)

    def _write_frame(self, frame: _Frame) -> None:
        with self._stats_lock:
            self._stats.accepted += 1
        frame_id = f"{frame.topic.strip('/').split('/', 1)[0]}/camera"
        data = encode_rgb(frame.rgb, self.images.format, self.images.jpeg_quality)
        image = compressed_image(frame.stamp_s, frame_id, data, self.images.format)
        self._log(frame.topic, CompressedImageChannel, image, frame.stamp_s, len(data) + 64)
        overlay = image_annotations(frame.stamp_s, frame.annotations)
        self._log(f"{frame.topic}/annotations", ImageAnnotationsChannel, overlay, frame.stamp_s, 64 * (1 + len(frame.annotations)))
        if frame.depth_mm is not None:
            depth = encode_depth(frame.depth_mm)
            self._log(f"{frame.topic}/depth", CompressedImageChannel, compressed_image(frame.stamp_s, frame_id, depth, "png"), frame.stamp_s, len(depth) + 64)

    # ---- hooks -------------------------------------------------------------------------------
    def _before_log(self, size: int) -> bool:
        """Called before each message of ``size`` bytes; False = drop it (output full)."""
        return True

    def _tick(self) -> None:
        """Called after each drain (about every ``poll_s``)."""

    def _close_output(self) -> None:
        """Called once on the writer thread after the last drain."""


def wait_idle(sink_: ThreadedFoxgloveSink, timeout_s: float = 10.0) -> bool:
    """Block until the sink's writer has taken everything queued (for tests and benchmarks)."""
    deadline = time.monotonic() + timeout_s
    while sink_.pending() and time.monotonic() < deadline:
        time.sleep(0.005)
    return sink_.pending() == 0
