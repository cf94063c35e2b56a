"""The source checkout qbotd runs from, and the shared data next to it (``../shared``).

For qbotd's own tests (an editable install of a checkout): ``REPO`` is the checkout's root,
``DATA`` the labelled camera images and the Kinect frame of ``../shared/data``;
:data:`needs_data` skips a test when they are not there.
"""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
"""The checkout's root (pyproject.toml, config/, docs/, tools/)."""
SHARED = REPO.parent / "shared"
DATA = SHARED / "data"
ROBOCUP = DATA / "robocup-msl"
KINECT = DATA / "kinect-rgbd"
QBOTD = REPO / ".venv" / "bin" / "qbotd"
"""The console script of the checkout's virtual environment (``make venv``)."""

needs_data = pytest.mark.skipif(not ROBOCUP.is_dir() or not KINECT.is_dir(), reason="shared test data not present")
