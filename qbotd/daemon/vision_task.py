"""The vision task: newest frame → perception pipeline in a worker thread → latest-perception slot.

The pipeline runs in a single-thread executor (OpenCV/numpy release the GIL, the event loop stays
free), or inline on the loop with ``inline=True`` — for fast-forwarded clocks (looptime,
``qbotd sim``), which cannot skip ahead while a thread future is pending.  A bad frame
(``FrameError``) is logged (rate-limited), counted and skipped, never fatal; but
``invalid_limit`` of them in a row is a camera that delivers nothing usable, reported once through
``on_invalid(reason)`` (the daemon faults, as for a silent camera) until a valid frame calls
``on_valid()``.  Everything that
touches the pipeline (``process``, ``apply_calibration``, the recalibrator) goes through
:meth:`VisionWorker.call` so it runs on the same thread, one call at a time.
"""

from __future__ import annotations

import asyncio
import dataclasses
from collections import deque
from collections.abc import Awaitable, Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Protocol

from qbotd.core.logsetup import get_logger
from qbotd.core.observation import Perception
from qbotd.core.robot import RgbdFrame
from qbotd.daemon.capture import CapturedFrame
from qbotd.daemon.slots import LatestSlot


class PerceptionPipeline(Protocol):
    """What the vision task runs on each frame (``qbotd.perception.pipeline.VisionPipeline``)."""

    def process(self, frame: RgbdFrame) -> Perception: ...

    def apply_calibration(self, cal: Any) -> None: ...

    def maintain(self) -> bool:
        """Deferred per-frame work (e.g. a self-training fold), run after the perception is out."""
        ...


@dataclass(slots=True)
class Processed:
    perception: Perception
    """As the pipeline produced it: stamps on the driver's clock (the contract; the fleet fuses it)."""
    arrival_s: float
    """When its frame was received (loop clock)."""
    done_s: float
    """When the perception was ready on the loop (loop clock)."""
    local: Perception
    """The same, re-stamped with the frame's arrival on the loop clock: what behaviors see."""


def restamp(perception: Perception, arrival_s: float) -> Perception:
    """A copy on the loop clock (the frame's arrival); the driver's stamp kept in extras.

    Behaviors compare stamps with ``ctx.now_s`` (loop time); driver stamps are on the driver's
    clock (world time for the fake), which need not share the loop's origin.
    """
    extras = {**perception.extras, "frame_stamp_s": perception.target.stamp_s}
    return dataclasses.replace(
        perception,
        target=dataclasses.replace(perception.target, stamp_s=arrival_s),
        obstacles=dataclasses.replace(perception.obstacles, stamp_s=arrival_s),
        extras=extras,
    )


AfterFrame = Callable[[RgbdFrame, Processed], Awaitable[None]]


class VisionWorker:
    """Runs the pipeline on every new frame; publishes :class:`Processed` into :attr:`perceptions`."""

    def __init__(
        self,
        frames: LatestSlot[CapturedFrame],
        *,
        inline: bool,
        thread_name: str,
        on_perception: Callable[[Processed, RgbdFrame], None],
        after_frame: AfterFrame | None = None,
        invalid_limit: int = 10,
        on_invalid: Callable[[str], None] | None = None,
        on_valid: Callable[[], None] | None = None,
    ) -> None:
        self.frames = frames
        self.perceptions: LatestSlot[Processed] = LatestSlot()
        self.pipeline: PerceptionPipeline | None = None
        self._executor = None if inline else ThreadPoolExecutor(max_workers=1, thread_name_prefix=thread_name)
        self._on_perception = on_perception
        self._after_frame = after_frame
        self._log = get_logger("vision")
        self.processed = 0
        self.frame_errors = 0
        self.invalid_streak = 0
        """Frames rejected in a row (0 after each valid one)."""
        self.invalid_limit = invalid_limit
        self.invalid = False
        """``invalid_limit`` frames in a row were rejected and no valid one came since."""
        self.last_frame_error = ""
        self._on_invalid = on_invalid
        self._on_valid = on_valid
        self.maintenance_errors = 0
        self.vision_ms: deque[float] = deque(maxlen=500)
        """Pipeline processing time per frame (its own measure), ms."""
        self.latency_s: deque[float] = deque(maxlen=3000)
        """Frame received → perception ready on the loop (queueing + processing + GIL waits), s."""
        self._busy_since_s: float | None = None

    async def call(self, fn: Callable[..., Any], *args: Any) -> Any:
        """Run ``fn(*args)`` where the pipeline runs (the worker thread, or inline)."""
        if self._executor is None:
            return fn(*args)
        return await asyncio.get_running_loop().run_in_executor(self._executor, fn, *args)

    async def run(self) -> None:
        from qbotd.perception.errors import FrameError

        loop = asyncio.get_running_loop()
        while True:
            captured = await self.frames.get()
            pipeline = self.pipeline
            if pipeline is None:
                continue  # startup is still building it
            self._busy_since_s = loop.time()
            try:
                perception: Perception = await self.call(pipeline.process, captured.frame)
            except FrameError as exc:
                self._rejected(str(exc))
                continue
            finally:
                self._busy_since_s = None
            self.invalid_streak = 0
            if self.invalid:
                self.invalid = False
                if self._on_valid is not None:
                    self._on_valid()
            done = loop.time()
            self.processed += 1
            self.vision_ms.append(perception.target.processing_ms)
            self.latency_s.append(done - captured.arrival_s)
            processed = Processed(perception, captured.arrival_s, done, restamp(perception, captured.arrival_s))
            self.perceptions.put(processed)
            self._on_perception(processed, captured.frame)
            self._maintain(pipeline)
            if self._after_frame is not None:
                await self._after_frame(captured.frame, processed)

    def _rejected(self, error: str) -> None:
        self.frame_errors += 1
        self.invalid_streak += 1
        self.last_frame_error = error
        if self.frame_errors <= 5 or self.frame_errors % 100 == 0:
            self._log.warning("bad frame skipped", error=error, count=self.frame_errors)
        if not self.invalid and self.invalid_streak >= self.invalid_limit:
            self.invalid = True
            if self._on_invalid is not None:
                self._on_invalid(f"{self.invalid_streak} invalid frames in a row (last: {error})")

    def _maintain(self, pipeline: PerceptionPipeline) -> None:
        """Queue the pipeline's deferred work behind the published frame without waiting for it:
        the single worker thread runs it before the next ``process``.  A failure is logged and
        counted, never raised into the task."""
        if self._executor is None:
            try:
                pipeline.maintain()
            except Exception as exc:  # noqa: BLE001 — deferred work must not end the vision task
                self._maintenance_failed(exc)
            return
        future = self._executor.submit(pipeline.maintain)
        future.add_done_callback(lambda f: None if f.cancelled() or f.exception() is None else self._maintenance_failed(f.exception()))

    def _maintenance_failed(self, exc: BaseException | None) -> None:
        self.maintenance_errors += 1
        if self.maintenance_errors <= 5 or self.maintenance_errors % 100 == 0:
            self._log.warning("pipeline maintenance failed", error=repr(exc), count=self.maintenance_errors)

    def busy_for_s(self, now_s: float) -> float:
        """How long the pipeline has been working on the current frame (0 when idle), s: a
        pipeline that hangs leaves the loop running on the last perception, so the daemon
        watches this."""
        return 0.0 if self._busy_since_s is None else now_s - self._busy_since_s

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)
