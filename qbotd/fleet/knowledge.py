"""What one robot knows about the fleet: its peers' latest states and the shared target estimate.

Pure glue between the mesh (decoded :class:`~qbotd.mesh.schema.State` messages), perception (this
robot's :class:`~qbotd.core.observation.TargetObservation`) and the fleet modes
(:class:`~qbotd.core.views.PeerView`, :class:`~qbotd.core.views.EstimateView`).  The
daemon's mesh component and ``qbotd sim`` both drive exactly this class.

Each peer's own observation (``State.target``) is fused once — keyed by (peer, observation stamp),
since a peer republishes its latest observation at the mesh rate until a newer frame replaces it.

Frames.  Every robot publishes its raw odometry pose and its sightings as its odometry placed them.
With ``joint`` (the default) the target filter is :class:`~qbotd.estimation.cooperative.CooperativeFilter`,
which also estimates every robot's odometry error; what this class hands the behaviors is then in
the *fleet frame*: peers' poses corrected by their estimated errors, this robot's pose through
:meth:`FleetKnowledge.fleet_pose`, the target as the joint filter has it.  Without it (the classic
:class:`~qbotd.estimation.target.TargetFilter`), the fleet frame is every robot's odometry as is.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from qbotd.core.geometry import Pose2D
from qbotd.core.observation import TargetObservation
from qbotd.core.views import EstimateView, PeerView
from qbotd.estimation.cooperative import CooperativeFilter, OdometryCorrection, OdometryErrorModel
from qbotd.estimation.target import (
    FilterSettings,
    ObservationNoise,
    TargetEstimate,
    TargetFilter,
    WorldObservation,
    observation_in_world,
)
from qbotd.mesh.schema import State, TargetReport


def report_of(obs: WorldObservation) -> TargetReport:
    return TargetReport(obs.stamp_s, obs.x_m, obs.y_m, obs.var_xx_m2, obs.var_xy_m2, obs.var_yy_m2)


def report_of_estimate(est: TargetEstimate) -> TargetReport:
    return TargetReport(
        est.stamp_s, est.x_m, est.y_m, est.var_xx_m2, est.var_xy_m2, est.var_yy_m2, est.vx_mps, est.vy_mps
    )


@dataclass(frozen=True, slots=True)
class JointSettings:
    """Whether (and for how many robots) the odometry errors are estimated with the target."""

    enabled: bool = True
    max_robots: int = 12
    """The largest fleet estimated jointly: every update costs O(n²) in the n robots, and every
    robot runs the filter on every sighting.  A larger fleet uses the classic filter (and a
    robot heard beyond this many in a joint one is fused without an error state)."""

    def applies_to(self, fleet_size: int) -> bool:
        return self.enabled and fleet_size <= self.max_robots
    model: OdometryErrorModel = OdometryErrorModel()


class FleetKnowledge:
    """Peers' latest views plus the target filter fed by own and peers' observations."""

    def __init__(
        self,
        robot_id: str,
        peer_timeout_s: float = 1.0,
        noise: ObservationNoise = ObservationNoise(),
        filter_settings: FilterSettings = FilterSettings(),
        joint: JointSettings = JointSettings(),
        fleet_size: int = 1,
    ) -> None:
        self.robot_id = robot_id
        self.peer_timeout_s = peer_timeout_s
        self.noise = noise
        self.settings = filter_settings
        self.filter: TargetFilter | CooperativeFilter = (
            CooperativeFilter(robot_id, filter_settings, joint.model, joint.max_robots)
            if joint.applies_to(fleet_size) else TargetFilter(filter_settings)
        )
        """The shared target filter: joint with the robots' odometry errors, or the classic one."""
        self._views: dict[str, tuple[PeerView, float]] = {}
        self.own_report: TargetReport | None = None
        self._own_unfused: tuple[WorldObservation, tuple[float, float]] | None = None
        self._fused: dict[str, float] = {}
        self.fused_own = 0
        self.fused_peer = 0
        self.ignored_future = 0

    def observe(self, pose: Pose2D, obs: TargetObservation, angular_radps: float = 0.0) -> WorldObservation | None:
        """Take this robot's own observation (taken at ``pose`` while turning at ``angular_radps``)
        for its next state message; returns it in the world frame.

        It is fused when it is published (:meth:`publish_report`), not now: the peers get this
        robot's sightings at the mesh rate (20 Hz) out of its camera's 30 Hz, and fusing every
        frame here would give each robot's filter 1.5× its own data and a different set of
        sightings from its peers' filters.  Fused at publication, every filter in the fleet
        takes the same sightings."""
        world = observation_in_world(pose, obs, self.noise, self.robot_id, angular_radps)
        if world is None:
            return None
        self.own_report = report_of(world)
        self._own_unfused = (world, (pose.x_m, pose.y_m))
        return world

    def publish_report(self) -> TargetReport | None:
        """This robot's latest sighting for the state it is about to publish, fused now if new."""
        if self._own_unfused is not None:
            world, observer = self._own_unfused
            self._own_unfused = None
            if self.fuse(world, observer):
                self.fused_own += 1
        return self.own_report

    def on_state(self, state: State, received_s: float) -> None:
        """Record a peer's state (already validated by the inbox) and fuse its observation.

        ``received_s`` is the fleet clock at arrival; an observation stamped more than the
        filter's ``max_lag_s`` after it is counted in ``ignored_future`` and not fused."""
        if state.robot_id == self.robot_id:
            return
        if state.frame == "world":
            if self.joint is not None:
                self.joint.move(state.robot_id, state.x_m, state.y_m)
            self._views[state.robot_id] = (
                PeerView(state.robot_id, state.stamp_s, state.x_m, state.y_m, state.theta_rad,
                         state.linear_mps, state.angular_radps, state.point_ahead_m, state.mode),
                received_s,
            )
        t = state.target
        if t is None or state.frame != "world":
            return
        if t.stamp_s > received_s + self.settings.max_lag_s:
            # Ahead of our clock: fused, it would move the filter there and make every real
            # observation too late to use (and, recorded, block this peer's later ones).
            self.ignored_future += 1
            return
        if self._fused.get(state.robot_id, -math.inf) >= t.stamp_s:
            return
        self._fused[state.robot_id] = t.stamp_s
        world = WorldObservation(t.stamp_s, t.x_m, t.y_m, t.var_xx_m2, t.var_xy_m2, t.var_yy_m2, state.robot_id)
        # The peer's position at its state's stamp stands in for where it stood at the frame
        # (≤ a frame period apart: ~1 cm on a 1 m lever, a negligible arm for its heading error).
        if self.fuse(world, (state.x_m, state.y_m)):
            self.fused_peer += 1

    @property
    def joint(self) -> CooperativeFilter | None:
        """The filter when it estimates the odometry errors too, else ``None``."""
        return self.filter if isinstance(self.filter, CooperativeFilter) else None

    def fuse(self, world: WorldObservation, observer: tuple[float, float]) -> bool:
        """Fuse one world-frame sighting by ``world.source`` made from odometry position ``observer``."""
        f = self.filter
        return f.update(world, observer) if isinstance(f, CooperativeFilter) else f.update(world)

    def track(self, pose: Pose2D) -> None:
        """This robot's odometry pose now (call it every control tick): its error turns with it."""
        if self.joint is not None:
            self.joint.move(self.robot_id, pose.x_m, pose.y_m)

    def correction(self, robot_id: str) -> OdometryCorrection:
        """A robot's estimated odometry error (zero without the joint filter)."""
        return OdometryCorrection() if self.joint is None else self.joint.correction(robot_id)

    def fleet_pose(self, pose: Pose2D) -> Pose2D:
        """This robot's odometry ``pose`` in the fleet frame."""
        return self.correction(self.robot_id).pose(pose)

    def peer_views(self, now_s: float) -> list[PeerView]:
        """Peers (fleet frame) heard within the timeout (``now_s`` on the receiving clock)."""
        limit = now_s - self.peer_timeout_s
        views = [view for view, heard in self._views.values() if heard >= limit]
        if self.joint is None:
            return views
        corrected = []
        for v in views:
            c = self.joint.correction(v.robot_id)
            corrected.append(PeerView(v.robot_id, v.stamp_s, v.x_m + c.dx_m, v.y_m + c.dy_m, v.theta_rad + c.dtheta_rad,
                                      v.linear_mps, v.angular_radps, v.point_ahead_m, v.mode))
        return corrected

    def estimate(self, t_s: float) -> TargetEstimate | None:
        """The shared target estimate (fleet frame)."""
        return self.filter.estimate(t_s)

    def estimate_view(self, t_s: float) -> EstimateView | None:
        est = self.estimate(t_s)
        if est is None:
            return None
        return EstimateView(est.stamp_s, est.x_m, est.y_m, est.vx_mps, est.vy_mps, est.last_update_s, est.started_s)

    def estimate_in_odometry(self, t_s: float, pose: Pose2D) -> EstimateView | None:
        """The shared estimate placed in this robot's own odometry frame (robot at odometry
        ``pose``), for modes that steer on the raw odometry pose."""
        view = self.estimate_view(t_s)
        if view is None or self.joint is None:
            return view
        c = self.joint.correction(self.robot_id)
        x, y = c.to_odometry(view.x_m, view.y_m, pose)
        cos, sin = math.cos(c.dtheta_rad), math.sin(c.dtheta_rad)
        vx, vy = cos * view.vx_mps + sin * view.vy_mps, -sin * view.vx_mps + cos * view.vy_mps
        return dataclasses.replace(view, x_m=x, y_m=y, vx_mps=vx, vy_mps=vy)
