"""The one interface the daemon and the simulator publish telemetry through.

Producers call ``record(topic, stamp_s, payload)`` with plain JSON-able payloads (SI units in the
keys) and ``record_image`` for camera frames; a sink (MCAP recorder, Foxglove live server, both, or
nothing) decides what to keep.  Topics are ``/<robot_id>/<suffix>`` with the suffixes below, or
``/world/<suffix>`` for the simulator's ground truth.  ``stamp_s`` is the run's clock: the event
loop's clock in the daemon, simulated time in simulation.  Sinks must be cheap and never raise into
the caller: recording must not break the control loop.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

# Standard topic suffixes (payload keys in parentheses).
POSE = "pose"  # x_m, y_m, theta_rad, frame_id
WHEEL_COMMAND = "wheel_cmd"  # linear_mps, angular_radps, left_mps, right_mps, saturated
MODE = "mode"  # mode, previous, cause
TARGET = "target"  # TargetObservation fields
ESTIMATE = "estimate"  # x_m, y_m, vx_mps, vy_mps, std_m, sources
OBSTACLES = "obstacles"  # ObstacleReport fields
MESH = "mesh"  # peers, lost, dropped, latency_ms
SAFETY = "safety"  # active (list of sensor names)
IMAGE = "image"  # record_image
LOG = "log"  # level, event, component, …


def topic(robot_id: str, suffix: str) -> str:
    """``/<robot_id>/<suffix>``."""
    return f"/{robot_id}/{suffix}"


class TelemetrySink(Protocol):
    """Where telemetry goes.  Implementations must not block for long or raise."""

    def record(self, topic: str, stamp_s: float, payload: Mapping[str, Any]) -> None: ...

    def record_image(
        self,
        topic: str,
        stamp_s: float,
        rgb: npt.NDArray[np.uint8],
        annotations: Sequence[Mapping[str, Any]] = (),
        depth_mm: npt.NDArray[np.uint16] | None = None,
    ) -> None:
        """A camera frame (H×W×3 RGB) with overlay annotations (points/circles in pixels) and,
        when given, its registered depth (H×W uint16 mm) so replay can re-run depth checks."""

    def close(self) -> None: ...


class NullSink:
    """Records nothing (the default when no ``--record``/``--foxglove`` is given)."""

    def record(self, topic: str, stamp_s: float, payload: Mapping[str, Any]) -> None:
        return None

    def record_image(
        self,
        topic: str,
        stamp_s: float,
        rgb: npt.NDArray[np.uint8],
        annotations: Sequence[Mapping[str, Any]] = (),
        depth_mm: npt.NDArray[np.uint16] | None = None,
    ) -> None:
        return None

    def close(self) -> None:
        return None
