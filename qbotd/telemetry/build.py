"""One call from settings to a ready ``TelemetrySink`` (the command-line flags that choose them
are the CLI's: :mod:`qbotd.cli.telemetry_args`).

``--record DIR`` writes ``DIR/<robot_id>-<UTC time>.mcap``; ``--record FILE.mcap`` writes that file
(it must not exist).  ``--foxglove`` serves live on 127.0.0.1:8765, ``--foxglove HOST:PORT``
elsewhere.  Both together record and serve through a :class:`~qbotd.telemetry.tee.TeeSink`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from qbotd.core.errors import QbotdError

if TYPE_CHECKING:  # numpy and friends load only when a sink is built (qbotd --help stays fast)
    from qbotd.telemetry.sink import TelemetrySink

DEFAULT_MAX_MB = 512.0
DEFAULT_IMAGE_HZ = 2.0


class TelemetryError(QbotdError):
    """Telemetry could not be set up (bad path, file exists, port in use)."""


def record_path(record: str, robot_id: str, now_s: float | None = None) -> Path:
    """The first file of a recording: ``record`` itself if it ends in ``.mcap``, else a new
    timestamped file inside the directory ``record``."""
    path = Path(record)
    if path.suffix == ".mcap":
        return path
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(time.time() if now_s is None else now_s))
    return path / f"{robot_id}-{stamp}.mcap"


def build_sink(
    record: str | None,
    foxglove: str | None,
    *,
    robot_id: str,
    max_bytes: int = int(DEFAULT_MAX_MB * 1024 * 1024),
    image_rate_hz: float = DEFAULT_IMAGE_HZ,
    image_format: str = "jpeg",
    on_full: str = "rotate",
    encircle_radius_m: float | None = None,
    metadata: Mapping[str, str] | None = None,
) -> TelemetrySink:
    """A sink for ``--record``/``--foxglove`` (``None`` = not given; ``foxglove=""`` = default
    address).  Raises :class:`TelemetryError` with a one-line message when it cannot start."""
    from qbotd.telemetry.bridge import ImageSettings
    from qbotd.telemetry.foxglove_live import FoxgloveLive, LiveServerError, parse_host_port
    from qbotd.telemetry.mcap_recorder import McapRecorder, RecorderError
    from qbotd.telemetry.sink import NullSink
    from qbotd.telemetry.tee import TeeSink

    if image_format not in ("jpeg", "png"):
        raise TelemetryError(f"image format must be jpeg or png, got {image_format!r}")
    if on_full not in ("rotate", "stop"):
        raise TelemetryError(f"on-full policy must be rotate or stop, got {on_full!r}")
    if not math.isfinite(image_rate_hz) or image_rate_hz < 0:
        raise TelemetryError(f"image rate must be >= 0 Hz, got {image_rate_hz}")
    sinks: list[TelemetrySink] = []
    meta = {"robot_id": robot_id, **dict(metadata or {})}
    try:
        if record is not None:
            path = record_path(record, robot_id)
            if path.exists():
                raise TelemetryError(f"{path}: already exists (refusing to overwrite a recording)")
            images = ImageSettings(rate_hz=image_rate_hz, format=image_format)  # type: ignore[arg-type]
            sinks.append(
                McapRecorder(path, max_bytes=max_bytes, on_full=on_full, images=images,  # type: ignore[arg-type]
                             metadata=meta, encircle_radius_m=encircle_radius_m)
            )
        if foxglove is not None:
            host, port = parse_host_port(foxglove)
            live_images = ImageSettings(rate_hz=max(image_rate_hz, 5.0) if image_rate_hz > 0 else 0.0, depth=False)
            sinks.append(FoxgloveLive(host, port, name=f"qbotd {robot_id}", images=live_images, encircle_radius_m=encircle_radius_m))
    except (RecorderError, LiveServerError) as exc:
        for s in sinks:
            s.close()
        raise TelemetryError(str(exc)) from None
    except TelemetryError:
        for s in sinks:
            s.close()
        raise
    if not sinks:
        return NullSink()
    return sinks[0] if len(sinks) == 1 else TeeSink(sinks)


def describe(sink: Any) -> dict[str, Any]:
    """Where a sink writes: ``{"record": [paths], "foxglove": url}`` (for a run's final report)."""
    from qbotd.telemetry.foxglove_live import FoxgloveLive
    from qbotd.telemetry.mcap_recorder import McapRecorder
    from qbotd.telemetry.tee import TeeSink

    out: dict[str, Any] = {}
    for s in sink.sinks if isinstance(sink, TeeSink) else (sink,):
        if isinstance(s, McapRecorder):
            out["record"] = [str(p) for p in s.paths()]
        elif isinstance(s, FoxgloveLive):
            out["foxglove"] = s.url
    return out
