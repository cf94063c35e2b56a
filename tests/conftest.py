"""Fixtures shared by the whole suite.  Helpers are imported from :mod:`qbotd.testing` (the
suite's one convention: fixtures here, helpers there, no test imports another)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from qbotd.testing.cli import run_qbotd


@pytest.fixture
def qbotd_cli() -> Callable[..., Any]:
    """:func:`qbotd.testing.cli.run_qbotd`: the real ``qbotd`` command in a subprocess."""
    return run_qbotd
