"""Recording subprocess for the crash test: records poses at 100 Hz until killed.

Prints ``step N`` after each 10 steps so the test knows how far it got.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from qbotd.telemetry.bridge import ImageSettings
from qbotd.telemetry.mcap_recorder import McapRecorder


def main() -> None:
    rec = McapRecorder(Path(sys.argv[1]), flush_interval_s=0.2, images=ImageSettings(rate_hz=5.0))
    rgb = np.full((120, 160, 3), 90, np.uint8)
    step = 0
    while True:
        t = step * 0.01
        rec.record("/qbot1/pose", t, {"x_m": step * 0.001, "y_m": 0.0, "theta_rad": 0.0})
        rec.record("/qbot1/mode", t, {"mode": "detection", "previous": "", "cause": str(step)})
        rec.record_image("/qbot1/image", t, rgb)
        step += 1
        if step % 10 == 0:
            print(f"step {step}", flush=True)
        time.sleep(0.01)


if __name__ == "__main__":
    main()
