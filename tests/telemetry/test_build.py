"""build_sink / the CLI flags: what gets recorded where, and clear errors."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import pytest

from qbotd import __version__
from qbotd.cli.telemetry_args import add_telemetry_arguments, sink_from_args
from qbotd.core.errors import QbotdError
from qbotd.telemetry.build import TelemetryError, build_sink, describe, record_path
from qbotd.telemetry.foxglove_live import FoxgloveLive
from qbotd.telemetry.mcap_recorder import McapRecorder
from qbotd.telemetry.reading import open_recording
from qbotd.telemetry.sink import NullSink
from qbotd.telemetry.tee import TeeSink


def _parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_telemetry_arguments(parser)
    return parser.parse_args(list(argv))


def test_no_flags_records_nothing() -> None:
    args = _parse()
    assert isinstance(sink_from_args(args, robot_id="qbot1"), NullSink)


def test_directory_gets_a_timestamped_file_per_robot(tmp_path: Path) -> None:
    path = record_path(str(tmp_path / "runs"), "qbot2", now_s=0.0)
    assert path == tmp_path / "runs" / "qbot2-19700101-000000.mcap"
    sink = build_sink(str(tmp_path / "runs"), None, robot_id="qbot2", encircle_radius_m=0.9)
    assert isinstance(sink, McapRecorder)
    sink.record("/qbot2/pose", 1.0, {"x_m": 1.0, "y_m": 0.0, "theta_rad": 0.0})
    sink.close()
    files = list((tmp_path / "runs").glob("qbot2-*.mcap"))
    assert len(files) == 1
    recording = open_recording(files[0])
    assert recording.metadata["qbotd"]["robot_id"] == "qbot2"
    assert recording.metadata["qbotd"]["qbotd_version"] == __version__
    assert recording.metadata["qbotd"]["encircle_radius_m"] == "0.9"
    assert recording.message_counts["/qbot2/pose"] == 1


def test_record_and_live_together_through_a_tee(tmp_path: Path) -> None:
    args = _parse("--record", str(tmp_path / "run.mcap"), "--foxglove", "127.0.0.1:0", "--record-max-mb", "2", "--record-image-hz", "0")
    sink = sink_from_args(args, robot_id="qbot1")
    assert isinstance(sink, TeeSink)
    rec, live = sink.sinks
    assert isinstance(rec, McapRecorder) and rec.max_bytes == 2 * 1024 * 1024 and rec.images.rate_hz == 0
    assert isinstance(live, FoxgloveLive) and live.host == "127.0.0.1"
    sink.record("/qbot1/mode", 0.5, {"mode": "detection"})
    time.sleep(0.1)
    where = describe(sink)
    sink.close()
    assert where == {"record": [str(tmp_path / "run.mcap")], "foxglove": f"ws://127.0.0.1:{live.port}"}
    assert live.stats().written >= 1
    assert open_recording(tmp_path / "run.mcap").message_counts["/qbot1/mode"] == 1


def test_existing_file_is_refused_with_one_line(tmp_path: Path) -> None:
    existing = tmp_path / "run.mcap"
    existing.write_bytes(b"keep me")
    with pytest.raises(QbotdError, match="already exists") as refused:
        sink_from_args(_parse("--record", str(existing)), robot_id="qbot1")
    assert refused.value.exit_code == 1
    assert existing.read_bytes() == b"keep me"
    with pytest.raises(TelemetryError, match="image format"):
        build_sink(str(tmp_path / "x.mcap"), None, robot_id="qbot1", image_format="gif")


def test_bad_flag_values_are_usage_errors(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["--record-max-mb", "0.5"], ["--record-image-hz", "-1"], ["--record-image-format", "bmp"]):
        with pytest.raises(SystemExit):
            _parse(*argv)
    assert "expected at least 1 MB" in capsys.readouterr().err
