"""Benchmarks behind ``qbotd bench``; each module registers one sub-command."""
