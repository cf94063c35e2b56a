"""The real producer: a Daemon on the fake driver records through the MCAP recorder.

Checks that what the daemon publishes lands on the documented channels with the run's clock,
and that plot and replay work on it.
"""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import pytest

from qbotd.config.robot import load_robot_config
from qbotd.daemon.app import Daemon, DaemonOptions
from qbotd.drivers.fake.driver import FakeDriver
from qbotd.perception.pipeline import VisionPipeline
from qbotd.telemetry.bridge import ImageSettings
from qbotd.telemetry.mcap_recorder import McapRecorder
from qbotd.telemetry.plots import plot_all
from qbotd.telemetry.reading import open_recording
from qbotd.telemetry.replay import replay

SMALL_CAMERA = [
    ("camera.width_px", 320), ("camera.height_px", 240), ("camera.fx_px", 262.5), ("camera.fy_px", 262.5),
    ("camera.cx_px", 159.5), ("camera.cy_px", 119.5), ("camera.rate_hz", 15.0),
]


@pytest.mark.slow
async def test_daemon_run_is_recorded(tmp_path: Path) -> None:
    config = load_robot_config(None, SMALL_CAMERA)
    path = tmp_path / "daemon.mcap"
    rec = McapRecorder(path, images=ImageSettings(rate_hz=5.0, format="png"), encircle_radius_m=config.control.standoff_m)
    daemon = Daemon(config, FakeDriver(config), sink=rec, options=DaemonOptions(serve_socket=False, image_period_s=0.2))
    task = asyncio.create_task(daemon.run())
    loop = asyncio.get_running_loop()
    start = loop.time()
    await asyncio.sleep(3.0)
    await daemon.stop()
    await asyncio.wait_for(task, 5.0)
    end = loop.time()
    rec.close()
    assert rec.stats().errors == 0, rec.stats().last_error

    recording = open_recording(path)
    counts = recording.message_counts
    for suffix in ("pose", "tf", "mode", "target", "obstacles", "wheel_cmd", "image", "image/annotations"):
        assert counts.get(f"/qbot1/{suffix}", 0) > 0, (suffix, sorted(counts))
    times = [m.stamp_s for m in recording.messages if m.topic.startswith("/qbot1/")]
    assert start - 0.5 <= min(times) and max(times) <= end + 0.5  # the daemon's loop clock
    modes = [p["mode"] for _, p in recording.json_on("/qbot1/mode")]
    assert modes and all(isinstance(m, str) for m in modes)

    infos = plot_all(recording, tmp_path / "plots")
    assert json.loads((tmp_path / "plots" / "figures.json").read_text())["paths"]["axes"]
    assert all(i.path.stat().st_size > 5000 for i in infos)

    pipeline = VisionPipeline(config.vision, config.camera.intrinsics(), config.camera.mount())
    report = replay(recording, pipeline, config.camera.intrinsics())
    assert report.frames > 0 and report.errors == 0
    assert report.compared == report.frames  # every frame paired with its observation
    assert report.missing_depth in (0, report.frames)  # the daemon passes depth for all frames or none
    assert report.lost == report.added == 0 and report.shifted == 0  # same images, same detections
