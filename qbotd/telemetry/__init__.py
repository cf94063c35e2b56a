"""qbotd.telemetry."""
