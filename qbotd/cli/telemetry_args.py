"""The telemetry flags of ``qbotd run`` and ``qbotd sim``, and the sink they choose.

::

    add_telemetry_arguments(parser)                  # in register()
    sink = sink_from_args(args, robot_id=…, encircle_radius_m=…)   # in the handler; sink.close() at the end

``--record DIR`` writes ``DIR/<robot_id>-<UTC time>.mcap``; ``--record FILE.mcap`` writes that file
(it must not exist).  ``--foxglove`` serves live on 127.0.0.1:8765, ``--foxglove HOST:PORT``
elsewhere.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Mapping
from typing import TYPE_CHECKING

from qbotd.telemetry.build import DEFAULT_IMAGE_HZ, DEFAULT_MAX_MB

if TYPE_CHECKING:
    from qbotd.telemetry.sink import TelemetrySink


def _non_negative(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text}")
    return value


def _megabytes(text: str) -> float:
    value = _non_negative(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected at least 1 MB, got {text}")
    return value


def add_telemetry_arguments(parser: argparse.ArgumentParser) -> None:
    """``--record``, ``--foxglove``, ``--record-max-mb``, ``--record-image-hz``,
    ``--record-image-format``, ``--record-on-full``."""
    group = parser.add_argument_group("telemetry")
    group.add_argument("--record", metavar="DIR|FILE.mcap", default=None, help="record the run to MCAP (a directory gets <robot>-<time>.mcap)")
    group.add_argument("--foxglove", metavar="HOST:PORT", nargs="?", const="", default=None, help="serve live to the Foxglove app (default 127.0.0.1:8765)")
    group.add_argument("--record-max-mb", type=_megabytes, default=DEFAULT_MAX_MB, help=f"size cap per MCAP file, MB (default {DEFAULT_MAX_MB:g})")
    group.add_argument("--record-image-hz", type=_non_negative, default=DEFAULT_IMAGE_HZ, help=f"camera frames kept per second, 0 = none (default {DEFAULT_IMAGE_HZ:g})")
    group.add_argument("--record-image-format", choices=("jpeg", "png"), default="jpeg", help="jpeg (small) or png (lossless, exact replay); depth is always 16-bit PNG")
    group.add_argument("--record-on-full", choices=("rotate", "stop"), default="rotate", help="at the size cap: start a new file (default) or stop recording")


def sink_from_args(args: argparse.Namespace, *, robot_id: str, encircle_radius_m: float | None = None, metadata: Mapping[str, str] | None = None) -> TelemetrySink:
    """:func:`~qbotd.telemetry.build.build_sink` from the flags of :func:`add_telemetry_arguments`;
    raises :class:`~qbotd.telemetry.build.TelemetryError` (a ``QbotdError``: one line, exit 1)."""
    from qbotd.telemetry.build import build_sink

    return build_sink(
        args.record, args.foxglove, robot_id=robot_id, max_bytes=int(args.record_max_mb * 1024 * 1024),
        image_rate_hz=args.record_image_hz, image_format=args.record_image_format, on_full=args.record_on_full,
        encircle_radius_m=encircle_radius_m, metadata=metadata,
    )
