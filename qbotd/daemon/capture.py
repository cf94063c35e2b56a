"""Camera capture: frames into a latest-frame slot, stalls detected, the device retried.

A frame that the vision task did not take before the next one arrived is overwritten and
counted (``LatestSlot.dropped``): vision always works on the newest frame and memory never grows.
No frame for the frame timeout (never less than two frame periods: a slow camera is not a stalled
one; the first frame gets the start-up limit) or an error from the device is a *stall*: reported
once through ``on_stall(reason)`` while capture keeps retrying; the next frame calls
``on_resume()``.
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
    ) -> None:
        self.camera = camera
        self.frames: LatestSlot[CapturedFrame] = LatestSlot()
        self.frame_timeout_s = max(frame_timeout_s, 2.0 / rate_hz)
        self.first_frame_timeout_s = max(self.frame_timeout_s, first_frame_timeout_s)
        self._on_stall = on_stall
        self._on_resume = on_resume
        self.received = 0
        self.errors = 0
        self.stalls = 0
        self.stalled = False

    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        timeout = self.first_frame_timeout_s
        while True:
            try:
                async with asyncio.timeout(timeout):
                    frame = await self.camera.read_frame()
            except TimeoutError:
                self._stall(f"no frame for {timeout:g} s")
                continue
            except Exception as exc:
                self.errors += 1
                self._stall(f"camera error: {exc!r}")
                await asyncio.sleep(self.frame_timeout_s)
                continue
            timeout = self.frame_timeout_s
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
