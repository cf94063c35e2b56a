"""The vision task runs the pipeline's deferred work (a self-training fold, ~5 ms) only after
that frame's perception is out, on the pipeline's own worker thread."""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from qbotd.core.observation import ObstacleReport, Perception, TargetObservation
from qbotd.core.robot import RgbdFrame
from qbotd.daemon.capture import CapturedFrame
from qbotd.daemon.slots import LatestSlot
from qbotd.daemon.vision_task import VisionWorker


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


async def _feed(worker: VisionWorker, frames: LatestSlot[CapturedFrame], n: int, done: Callable[[int], bool]) -> bool:
    """Run the worker over ``n`` frames, each until ``done(seq)`` (or 2 s); whether its task was
    still running at the end."""
    task = asyncio.create_task(worker.run())
    try:
        rgb = np.zeros((48, 64, 3), np.uint8)
        for seq in range(n):
            frames.put(CapturedFrame(RgbdFrame(rgb, None, float(seq), seq), 0.0))
            for _ in range(200):
                if done(seq):
                    break
                await asyncio.sleep(0.01)
        return not task.done()
    finally:
        task.cancel()
        worker.close()


async def test_maintain_runs_after_the_perception_is_published_on_the_worker_thread() -> None:
    frames: LatestSlot[CapturedFrame] = LatestSlot()
    published: list[list[tuple[str, str]]] = []
    pipeline = RecordingPipeline()
    worker = VisionWorker(
        frames, inline=False, thread_name="vision-test",
        on_perception=lambda processed, frame: published.append(list(pipeline.calls)),
    )
    worker.pipeline = pipeline
    await _feed(worker, frames, 2, lambda seq: sum(name == "maintain" for name, _ in pipeline.calls) > seq)
    assert [name for name, _ in pipeline.calls] == ["process", "maintain", "process", "maintain"]
    # Each perception went out before that frame's maintenance ran.
    assert [[n for n, _ in seen] for seen in published] == [["process"], ["process", "maintain", "process"]]
    assert {thread for _, thread in pipeline.calls} == {pipeline.calls[0][1]}
    assert pipeline.calls[0][1].startswith("vision-test")


class FailingMaintenance(RecordingPipeline):
    def maintain(self) -> bool:
        super().maintain()
        raise RuntimeError("table rebuild failed")


async def test_failing_maintenance_is_counted_and_the_next_frames_still_go_through() -> None:
    frames: LatestSlot[CapturedFrame] = LatestSlot()
    pipeline = FailingMaintenance()
    worker = VisionWorker(frames, inline=False, thread_name="vision-test", on_perception=lambda p, f: None)
    worker.pipeline = pipeline
    alive = await _feed(worker, frames, 3, lambda seq: worker.maintenance_errors > seq)
    assert alive
    assert worker.processed == 3 and worker.maintenance_errors == 3
