"""What one robot knows about the fleet: its peers' latest states and the shared target estimate.

Pure glue between the mesh (decoded :class:`~qbotd.mesh.schema.State` messages), perception (this
robot's :class:`~qbotd.perception.observation.TargetObservation`) and the fleet modes
(:class:`~qbotd.estimation.views.PeerView`, :class:`~qbotd.estimation.views.EstimateView`).  The
daemon's mesh component and ``qbotd sim`` both drive exactly this class.

Each peer's own observation (``State.target``) is fused once — keyed by (peer, observation stamp),
since a peer republishes its latest observation at the mesh rate until a newer frame replaces it.
"""

from __future__ import annotations

import math

from qbotd.estimation.views import EstimateView, PeerView
from qbotd.estimation.target import (
    FilterSettings,
    ObservationNoise,
    TargetEstimate,
    TargetFilter,
    WorldObservation,
    observation_in_world,
)
from qbotd.geometry import Pose2D
from qbotd.mesh.schema import State, TargetReport
from qbotd.perception.observation import TargetObservation


def report_of(obs: WorldObservation) -> TargetReport:
    return TargetReport(obs.stamp_s, obs.x_m, obs.y_m, obs.var_xx_m2, obs.var_xy_m2, obs.var_yy_m2)


def report_of_estimate(est: TargetEstimate) -> TargetReport:
    return TargetReport(
        est.stamp_s, est.x_m, est.y_m, est.var_xx_m2, est.var_xy_m2, est.var_yy_m2, est.vx_mps, est.vy_mps
    )


class FleetKnowledge:
    """Peers' latest views plus the target filter fed by own and peers' observations."""

    def __init__(
        self,
        robot_id: str,
        peer_timeout_s: float = 1.0,
        noise: ObservationNoise = ObservationNoise(),
        filter_settings: FilterSettings = FilterSettings(),
    ) -> None:
        self.robot_id = robot_id
        self.peer_timeout_s = peer_timeout_s
        self.noise = noise
        self.filter = TargetFilter(filter_settings)
        self._views: dict[str, tuple[PeerView, float]] = {}
        self.own_report: TargetReport | None = None
        self._fused: dict[str, float] = {}
        self.fused_own = 0
        self.fused_peer = 0
        self.ignored_future = 0

    def observe(self, pose: Pose2D, obs: TargetObservation, angular_radps: float = 0.0) -> WorldObservation | None:
        """Fuse this robot's own observation (taken at ``pose`` while turning at
        ``angular_radps``); returns it in the world frame."""
        world = observation_in_world(pose, obs, self.noise, self.robot_id, angular_radps)
        if world is None:
            return None
        if self.filter.update(world):
            self.fused_own += 1
        self.own_report = report_of(world)
        return world

    def on_state(self, state: State, received_s: float) -> None:
        """Record a peer's state (already validated by the inbox) and fuse its observation.

        ``received_s`` is the fleet clock at arrival; an observation stamped more than the
        filter's ``max_lag_s`` after it is counted in ``ignored_future`` and not fused."""
        if state.robot_id == self.robot_id:
            return
        if state.frame == "world":
            self._views[state.robot_id] = (
                PeerView(state.robot_id, state.stamp_s, state.x_m, state.y_m, state.theta_rad,
                         state.linear_mps, state.angular_radps, state.point_ahead_m, state.mode),
                received_s,
            )
        t = state.target
        if t is None or state.frame != "world":
            return
        if t.stamp_s > received_s + self.filter.settings.max_lag_s:
            # Ahead of our clock: fused, it would move the filter there and make every real
            # observation too late to use (and, recorded, block this peer's later ones).
            self.ignored_future += 1
            return
        if self._fused.get(state.robot_id, -math.inf) >= t.stamp_s:
            return
        self._fused[state.robot_id] = t.stamp_s
        world = WorldObservation(t.stamp_s, t.x_m, t.y_m, t.var_xx_m2, t.var_xy_m2, t.var_yy_m2, state.robot_id)
        if self.filter.update(world):
            self.fused_peer += 1

    def peer_views(self, now_s: float) -> list[PeerView]:
        """Peers (world frame) heard within the timeout (``now_s`` on the receiving clock)."""
        limit = now_s - self.peer_timeout_s
        return [view for view, heard in self._views.values() if heard >= limit]

    def estimate(self, t_s: float) -> TargetEstimate | None:
        return self.filter.estimate(t_s)

    def estimate_view(self, t_s: float) -> EstimateView | None:
        est = self.filter.estimate(t_s)
        if est is None:
            return None
        return EstimateView(est.stamp_s, est.x_m, est.y_m, est.vx_mps, est.vy_mps, est.last_update_s, est.started_s)
