"""Shared helpers: recordings made by the real recorder from the seeded fleet workload."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from qbotd.telemetry.bridge import ImageSettings
from qbotd.telemetry.mcap_recorder import McapRecorder
from qbotd.telemetry.workload import FleetWorkload, WorkloadStats

MakeRecording = Callable[..., tuple[Path, WorkloadStats, McapRecorder]]


@pytest.fixture
def make_recording(tmp_path: Path) -> MakeRecording:
    def make(
        name: str = "run.mcap",
        *,
        robots: int = 2,
        duration_s: float = 3.0,
        rate_hz: float = 20.0,
        frame_hz: float = 5.0,
        image_hz: float = 2.0,
        image_format: str = "jpeg",
        images: bool = True,
        seed: int = 1,
        **recorder_kw: object,
    ) -> tuple[Path, WorkloadStats, McapRecorder]:
        path = tmp_path / name
        rec = McapRecorder(
            path, images=ImageSettings(rate_hz=image_hz, format=image_format),  # type: ignore[arg-type]
            encircle_radius_m=0.8, **recorder_kw,  # type: ignore[arg-type]
        )
        stats = FleetWorkload(robots, seed=seed).run(rec, duration_s, rate_hz=rate_hz, frame_hz=frame_hz, images=images)
        rec.close()
        return path, stats, rec

    return make
