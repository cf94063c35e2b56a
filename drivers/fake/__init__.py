"""The fake driver: a robot in the simulated world (in-process or over ZeroMQ)."""
