"""Send the same telemetry to several sinks (recording and live view together)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from qbotd.telemetry.sink import TelemetrySink


class TeeSink:
    """Fans every call out to ``sinks``; one sink failing never stops the others."""

    def __init__(self, sinks: Sequence[TelemetrySink]) -> None:
        self.sinks = tuple(sinks)

    def record(self, topic: str, stamp_s: float, payload: Mapping[str, Any]) -> None:
        for s in self.sinks:
            try:
                s.record(topic, stamp_s, payload)
            except Exception:  # noqa: BLE001,S112 - sinks must not raise into the caller
                continue

    def record_image(
        self,
        topic: str,
        stamp_s: float,
        rgb: npt.NDArray[np.uint8],
        annotations: Sequence[Mapping[str, Any]] = (),
        depth_mm: npt.NDArray[np.uint16] | None = None,
    ) -> None:
        for s in self.sinks:
            try:
                s.record_image(topic, stamp_s, rgb, annotations, depth_mm=depth_mm)
            except Exception:  # noqa: BLE001,S112
                continue

    def close(self) -> None:
        for s in self.sinks:
            try:
                s.close()
            except Exception:  # noqa: BLE001,S112
                continue
