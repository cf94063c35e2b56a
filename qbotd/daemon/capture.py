"""Camera capture: frames into a latest-frame slot, stalls detected, the device retried.

A frame that the vision task did not take before the next one arrived is overwritten and
counted (``LatestSlot.dropped``): vision always works on the newest frame and memory never grows.
No frame for the frame timeout (never less than two frame periods: a slow camera is not a stalled
one; the first frame gets the start-up limit) or an error from the device is a *stall*: reported
once through ``on_stall(reason)`` while capture keeps retrying; the next frame calls
``on_resume()``.

Stale data never looks fresh: a frame whose ``stamp_s`` does not advance past the previous one's,
or that repeats its ``seq``, is not a frame — it is counted (``repeated``) and dropped, and it does
not hold off the stall timeout; ``max_repeats`` of them in a row is a stall at once (a camera that
replays one image at 30 Hz is broken, not slow).  A ``seq`` that goes back with a newer stamp is a
restarted camera, and accepted.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass

from qbotd.core.robot import RgbdFrame
from qbotd.daemon.slots import LatestSlot
from qbotd.drivers.contracts import Camera


@dataclass(slots=True)
class CapturedFrame:
    frame: RgbdFrame
    arrival_s: float
    """When the frame was received, on the event loop's clock."""


class CameraCapture:
    """The capture task's state and loop."""

    def __init__(
        self,
        camera: Camera,
        *,
        frame_timeout_s: float,
        rate_hz: float,
        first_frame_timeout_s: float,
        on_stall: Callable[[str], None],
        on_resume: Callable[[], None],
        max_repeats: int = 8,
    ) -> None:
        self.camera = camera
        self.frames: LatestSlot[CapturedFrame] = LatestSlot()
        self.frame_timeout_s = max(frame_timeout_s, 2.0 / rate_hz)
        self.first_frame_timeout_s = max(self.frame_timeout_s, first_frame_timeout_s)
        self._on_stall = on_stall
        self._on_resume = on_resume
        self.received = 0
        self.repeated = 0
        """Frames dropped because their stamp or sequence number did not advance."""
        self.errors = 0
        self.stalls = 0
        self.stalled = False
        self._last: tuple[int, float] | None = None
        self.max_repeats = max_repeats
        self._repeat_streak = 0

    def _advances(self, frame: RgbdFrame) -> bool:
        last = self._last
        return last is None or (frame.stamp_s > last[1] and frame.seq != last[0])

    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        timeout = self.first_frame_timeout_s
        deadline = loop.time() + timeout
        while True:
            try:
                async with asyncio.timeout_at(deadline):
                    frame = await self.camera.read_frame()
            except TimeoutError:
                repeated = f" ({self.repeated} repeated frames dropped)" if self.repeated else ""
                self._stall(f"no new frame for {timeout:g} s{repeated}")
                deadline = loop.time() + self.frame_timeout_s
                continue
            except Exception as exc:
                self.errors += 1
                self._stall(f"camera error: {exc!r}")
                await asyncio.sleep(self.frame_timeout_s)
                deadline = loop.time() + self.frame_timeout_s
                continue
            if not self._advances(frame):
                self.repeated += 1
                self._repeat_streak += 1
                if self._repeat_streak >= self.max_repeats:
                    self._stall(f"{self._repeat_streak} repeated frames in a row (seq {frame.seq}, stamp {frame.stamp_s:.3f} s)")
                continue
            self._repeat_streak = 0
            self._last = (frame.seq, frame.stamp_s)
            timeout = self.frame_timeout_s
            deadline = loop.time() + timeout
            self.received += 1
            self.frames.put(CapturedFrame(frame, loop.time()))
            if self.stalled:
                self.stalled = False
                self._on_resume()

    def _stall(self, reason: str) -> None:
        if self.stalled:
            return
        self.stalled = True
        self.stalls += 1
        self._on_stall(reason)
