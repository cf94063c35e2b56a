"""Telemetry: record runs to MCAP, serve them live to Foxglove, plot and replay them.

Producers publish through :class:`~qbotd.telemetry.sink.TelemetrySink`; the CLI builds one with
:func:`build_sink` / :func:`sink_from_args` after :func:`add_telemetry_arguments`.  Heavy modules
(foxglove, cv2, matplotlib) are imported only when a sink or a tool is actually built.
"""

from qbotd.telemetry.build import add_telemetry_arguments, build_sink, describe, sink_from_args

__all__ = ["add_telemetry_arguments", "build_sink", "describe", "sink_from_args"]
