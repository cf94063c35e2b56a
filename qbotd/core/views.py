"""What estimation hands the fleet behaviors: peers' states and the shared target estimate.

Produced by :mod:`qbotd.fleet.knowledge` from mesh messages and observations, consumed by
:mod:`qbotd.behaviors.fleet_modes` (data flows estimation → behavior).  Stamps are on the fleet
clock; positions in the shared world frame, metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class PeerView:
    """A peer's last published state (world frame) and its stamp on the fleet clock."""

    robot_id: str
    stamp_s: float
    x_m: float
    y_m: float
    theta_rad: float
    linear_mps: float = 0.0
    angular_radps: float = 0.0
    point_ahead_m: float = 0.0
    """The signed distance of the point this peer's safety layer controls."""
    mode: str = ""

    def carried_to(self, t_s: float, max_extrapolation_s: float = 0.5) -> tuple[tuple[float, float], tuple[float, float]]:
        """(centre, controlled point) carried forward to ``t_s`` along the arc of the published
        (v, ω), over at most ``max_extrapolation_s`` (a silent peer is not dead-reckoned far)."""
        dt = min(max(t_s - self.stamp_s, 0.0), max_extrapolation_s)
        mid = self.theta_rad + 0.5 * self.angular_radps * dt
        x = self.x_m + self.linear_mps * math.cos(mid) * dt
        y = self.y_m + self.linear_mps * math.sin(mid) * dt
        th = self.theta_rad + self.angular_radps * dt
        return (x, y), (x + self.point_ahead_m * math.cos(th), y + self.point_ahead_m * math.sin(th))


@dataclass(frozen=True, slots=True)
class EstimateView:
    """The shared target estimate as the fleet modes need it."""

    stamp_s: float
    x_m: float
    y_m: float
    vx_mps: float = 0.0
    vy_mps: float = 0.0
    last_update_s: float = -math.inf
    """When the last observation (anyone's) was fused, fleet clock."""
    started_s: float = -math.inf
    """Since when the filter has tracked this target without a restart, fleet clock."""
