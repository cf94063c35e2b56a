"""Make the daemon test harness importable here (the shared-helper move to ``qbotd.testing`` is #17's)."""

from __future__ import annotations

import sys
from pathlib import Path

for helpers in ("labops", "daemon", "telemetry", "qbot2"):  # scenes; daemon_harness; test_live's RFC 6455 client; the pty daemon
    here = str(Path(__file__).resolve().parents[1] / helpers)
    if here not in sys.path:
        sys.path.insert(0, here)
