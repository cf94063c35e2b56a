"""Fixtures of the QBot2 driver tests."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from qbotd.world.kobuki_sim import SimulatedKobuki


@pytest.fixture
def sim() -> Iterator[SimulatedKobuki]:
    """A simulated Kobuki streaming on a fresh pseudo-terminal (``sim.device``)."""
    s = SimulatedKobuki()
    s.start()
    yield s
    s.stop()
