"""qbotd.sim."""
