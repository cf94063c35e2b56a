"""Telemetry: record runs to MCAP, serve them live to Foxglove, plot and replay them."""
