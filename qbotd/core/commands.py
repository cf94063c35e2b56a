"""Commands behaviors produce for the base."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class VelocityCommand:
    """Body velocity: forward speed m/s and yaw rate rad/s (REP-103, counter-clockwise > 0)."""

    linear_mps: float = 0.0
    angular_radps: float = 0.0

    def is_finite(self) -> bool:
        return math.isfinite(self.linear_mps) and math.isfinite(self.angular_radps)


STOP = VelocityCommand(0.0, 0.0)
