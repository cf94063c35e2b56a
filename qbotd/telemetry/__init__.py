"""Telemetry: record runs to MCAP, serve them live to Foxglove, plot and replay them.

Producers publish through :class:`~qbotd.telemetry.sink.TelemetrySink`; :func:`~qbotd.telemetry.build.build_sink`
makes one (the CLI's flags for it are in :mod:`qbotd.cli.telemetry_args`).  Heavy modules
(foxglove, cv2, matplotlib) are imported only when a sink or a tool is actually built.
"""
