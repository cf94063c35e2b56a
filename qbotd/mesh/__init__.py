"""qbotd.mesh."""
