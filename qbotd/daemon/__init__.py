"""qbotd.daemon."""
