"""Fixtures of the QBot2 driver tests: the simulated Kobuki on a real pseudo-terminal."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from qbotd.worldio.kobuki_pty import SimulatedKobuki


@pytest.fixture
def sim() -> Iterator[SimulatedKobuki]:
    """A Kobuki on a pseudo-terminal (``sim.device``), at the origin, stopped after the test."""
    s = SimulatedKobuki()
    s.start()
    yield s
    s.stop()
