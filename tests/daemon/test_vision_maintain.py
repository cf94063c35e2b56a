"""The vision task runs the pipeline's deferred work (a self-training fold, ~5 ms) only after
that frame's perception is out, on the pipeline's own worker thread."""

from __future__ import annotations

import asyncio
import threading
from typing import Any

import numpy as np

from qbotd.daemon.capture import CapturedFrame
from qbotd.daemon.slots import LatestSlot
from qbotd.daemon.vision_task import VisionWorker
from qbotd.drivers.contracts import RgbdFrame
from qbotd.perception.observation import ObstacleReport, Perception, TargetObservation


class RecordingPipeline:
    def __init__(self) -> None:
        self.calls: list[tuple[str, str]] = []

    def process(self, frame: RgbdFrame) -> Perception:
        self.calls.append(("process", threading.current_thread().name))
        return Perception(TargetObservation.missing(frame.stamp_s, "nothing"), ObstacleReport(frame.stamp_s), frame.seq, {})

    def apply_calibration(self, cal: Any) -> None:
        return None

    def maintain(self) -> bool:
        self.calls.append(("maintain", threading.current_thread().name))
        return False


async def test_maintain_runs_after_the_perception_is_published_on_the_worker_thread() -> None:
    frames: LatestSlot[CapturedFrame] = LatestSlot()
    published: list[list[tuple[str, str]]] = []
    pipeline = RecordingPipeline()
    worker = VisionWorker(
        frames, inline=False, thread_name="vision-test",
        on_perception=lambda processed, frame: published.append(list(pipeline.calls)),
    )
    worker.pipeline = pipeline
    task = asyncio.create_task(worker.run())
    try:
        rgb = np.zeros((48, 64, 3), np.uint8)
        for seq in range(2):
            frames.put(CapturedFrame(RgbdFrame(rgb, None, float(seq), seq), 0.0))
            for _ in range(200):
                if sum(name == "maintain" for name, _ in pipeline.calls) > seq:
                    break
                await asyncio.sleep(0.01)
    finally:
        task.cancel()
        worker.close()
    assert [name for name, _ in pipeline.calls] == ["process", "maintain", "process", "maintain"]
    # Each perception went out before that frame's maintenance ran.
    assert [[n for n, _ in seen] for seen in published] == [["process"], ["process", "maintain", "process"]]
    assert {thread for _, thread in pipeline.calls} == {pipeline.calls[0][1]}
    assert pipeline.calls[0][1].startswith("vision-test")
