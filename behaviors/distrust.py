"""Safety that does not trust the network: own depth, stale and silent peers, holding.

The fleet modes steer on peers' published poses; the network can lose, delay or cut them.  What
this module adds to the safety layer (all pure, state and time in, constraints out):

- **Own depth.**  :func:`depth_points` turns the depth camera's :class:`ObstacleReport` (the
  nearest point in the driving corridor, the nearest point in each blocked sector) into
  world-frame points; each becomes a hard obstacle of ``depth_clearance_m`` (the robot's radius
  plus a margin: the point lies on the surface of whatever was seen).
- **Stale and silent peers.**  A peer whose newest state is older than ``trust_age_s`` is no
  longer a cooperating neighbour (half of the pairwise barrier each) but an uncertain disc this
  robot avoids alone: centred where it last reported itself, radius ``safety_distance +
  top_speed × (age − trust_age_s)``, growing at ``top_speed`` (:class:`~behaviors.barrier.Obstacle`
  with ``growth_mps``).  It grows until a fresh message or this robot's depth resolves it: a
  depth point inside the disc (or within ``resolve_slack_m`` of it; not next to a peer heard
  within the timeout) re-anchors it there, the point pushed back by the robot's radius, and its
  growth restarts from that frame's time.  Seen standing still (two sightings ``still_after_s``
  apart within ``still_within_m``), it grows at ``still_growth_mps`` only: a dead robot is
  only moved by a push (the ball's), a deaf one holds and moves only to evade the ball, and the
  next sighting re-anchors it.  Any object
  inside the disc is taken for the peer — a wall or a box there can be mistaken for it.
- **Holding.**  When the hard constraints cannot be met together, the robot stops translating
  and holds, turning in place toward the nearest unresolved disc so its depth can resolve it; a
  robot that has heard no peer for ``hold_after_silence_s`` holds still (it would otherwise
  circle on stale data).  The reason is returned, for ``qbotd status``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from qbotd.behaviors.barrier import Obstacle
from qbotd.core.views import PeerView
from qbotd.core.geometry import Pose2D
from qbotd.core.observation import ObstacleReport

Vec2 = tuple[float, float]


@dataclass(frozen=True, slots=True)
class DistrustSettings:
    """See the module doc; SI units."""

    enabled: bool = True
    trust_age_s: float = 0.5
    """A peer's state younger than this is trusted as it is (extrapolated, cooperative barrier)."""
    peer_top_speed_mps: float = 0.5
    """How fast a peer that is not heard may be moving (the Kobuki's wheel limit)."""
    robot_radius_m: float = 0.18
    depth_clearance_m: float = 0.25
    """Centre distance kept from a point the depth camera sees (robot radius + margin)."""
    depth_memory_s: float = 1.5
    """Depth points are remembered this long (world frame), so an obstacle the robot turned
    away from still constrains it — the camera sees 57° of the 360° around it."""
    depth_cell_m: float = 0.15
    """Remembered points are kept one per cell of this size (the newest)."""
    depth_reach_m: float = 1.2
    """Remembered points farther than this from the robot are not used."""
    still_after_s: float = 0.5
    still_within_m: float = 0.1
    still_growth_mps: float = 0.15
    """Growth of a disc whose peer depth saw standing still (see the module doc)."""
    resolve_slack_m: float = 0.3
    """A depth point this far outside a disc (beyond the robot's radius) still re-anchors it:
    a dead robot can be pushed (by the ball, by another robot) out of where it stopped."""
    fresh_peer_exclusion_m: float = 0.3
    """A depth point this close to the centre of a peer heard within the timeout is that peer
    (neither an obstacle to remember nor a silent one)."""
    hold_after_silence_s: float = 1.5
    """Heard no peer for this long (after having heard one): hold position."""
    look_rate_radps: float = 0.8
    """Turn rate while holding for an unresolved disc (toward it); also the yaw-rate cap of any
    motion while holding."""


@dataclass(frozen=True, slots=True)
class DepthPoints:
    """World-frame obstacle points from one depth frame."""

    stamp_s: float
    points: tuple[Vec2, ...] = ()


def depth_points(report: ObstacleReport, pose: Pose2D) -> DepthPoints:
    """The report's obstacle points in the world frame, for the robot at ``pose`` (its pose at
    the frame's stamp): the corridor's nearest point and, for every blocked sector, its nearest
    point at the sector's centre bearing (at ``sector_range_m`` when the report has no ranges)."""
    pts: list[Vec2] = []
    if math.isfinite(report.nearest_m) and report.nearest_m > 0.0:
        x = report.nearest_m
        pts.append(pose.to_world(x, x * math.tan(report.nearest_bearing_rad)))
    ranges = report.sector_nearest_m
    for i, (bearing, free) in enumerate(zip(report.sector_bearings_rad, report.sectors_free)):
        if free:
            continue
        r = ranges[i] if i < len(ranges) and math.isfinite(ranges[i]) else report.sector_range_m
        if r > 0.0:
            pts.append(pose.to_world(r * math.cos(bearing), r * math.sin(bearing)))
    return DepthPoints(report.stamp_s, tuple(pts))


@dataclass(slots=True)
class _Anchor:
    x_m: float
    y_m: float
    since_s: float
    """When the peer was last known to be exactly here (its state's stamp or a depth frame's)."""
    stamp_s: float
    """The stamp of the peer's state this anchor started from (a newer state replaces it)."""
    seen_s: float = -math.inf
    """When depth first saw it at (about) this place."""
    still: bool = False


@dataclass(frozen=True, slots=True)
class Uncertain:
    """A peer that is not trusted now, as a disc."""

    robot_id: str
    x_m: float
    y_m: float
    radius_m: float
    """Centre distance to keep now (safety distance + growth)."""
    growth_mps: float


@dataclass(slots=True)
class DistrustState:
    """Per robot: the anchors of peers that are stale or silent and the remembered depth points
    (one instance per controller)."""

    settings: DistrustSettings = DistrustSettings()
    anchors: dict[str, _Anchor] = field(default_factory=dict)
    memory: dict[tuple[int, int], tuple[float, float, float]] = field(default_factory=dict)
    """Depth points by grid cell: (x, y, stamp)."""
    _last_depth_s: float = -math.inf

    def remember(self, now_s: float, depth: DepthPoints | None, own: Vec2, fresh: Sequence[Vec2] = ()) -> list[Vec2]:
        """Add a new depth frame's points — those no trusted peer (centres ``fresh``) explains:
        a peer that moves on would leave phantom obstacles behind — and return the remembered
        points near the robot now."""
        s = self.settings
        if depth is not None and depth.stamp_s > self._last_depth_s:
            self._last_depth_s = depth.stamp_s
            for x, y in _unexplained(depth.points, fresh, s.fresh_peer_exclusion_m):
                self.memory[(math.floor(x / s.depth_cell_m), math.floor(y / s.depth_cell_m))] = (x, y, depth.stamp_s)
        if not self.memory:
            return []
        oldest = now_s - s.depth_memory_s
        reach2 = s.depth_reach_m**2
        out: list[Vec2] = []
        for cell, (x, y, t) in list(self.memory.items()):
            if t < oldest:
                del self.memory[cell]
            elif (x - own[0]) ** 2 + (y - own[1]) ** 2 <= reach2:
                out.append((x, y))
        return out

    def split(
        self,
        now_s: float,
        peers: Sequence[PeerView],
        silent: Sequence[PeerView],
        depth: DepthPoints | None,
        safety_distance_m: float,
        own: Vec2,
    ) -> tuple[list[PeerView], list[Uncertain], list[Vec2]]:
        """Trusted peers (cooperative barrier), uncertain discs and remembered depth points (both
        hard obstacles) at ``now_s``."""
        s = self.settings
        trusted: list[PeerView] = []
        stale: list[PeerView] = []
        for p in peers:
            (trusted if now_s - p.stamp_s <= s.trust_age_s else stale).append(p)
        stale += silent
        keep = {p.robot_id for p in stale}
        for rid in [r for r in self.anchors if r not in keep]:
            del self.anchors[rid]  # heard again in time: the mesh resolved it
        fresh = [p.carried_to(now_s)[0] for p in peers]  # within the timeout: roughly where they are
        points = _unexplained(self.remember(now_s, depth, own, fresh), fresh, s.fresh_peer_exclusion_m)
        new = depth.points if depth is not None and depth.stamp_s == self._last_depth_s else ()
        seen = _unexplained(new, fresh, s.fresh_peer_exclusion_m) if new else []
        discs: list[Uncertain] = []
        for p in stale:
            a = self.anchors.get(p.robot_id)
            if a is None or a.stamp_s < p.stamp_s:
                a = _Anchor(p.x_m, p.y_m, p.stamp_s, p.stamp_s)
                self.anchors[p.robot_id] = a
            radius = self._radius(a, now_s, safety_distance_m)
            if seen and depth is not None and depth.stamp_s > a.since_s:
                best = min(seen, key=lambda q: (q[0] - a.x_m) ** 2 + (q[1] - a.y_m) ** 2)
                if math.dist(best, (a.x_m, a.y_m)) <= radius - safety_distance_m + s.robot_radius_m + s.resolve_slack_m:
                    x, y = _behind(best, s.robot_radius_m, own)
                    if math.hypot(x - a.x_m, y - a.y_m) > s.still_within_m or not math.isfinite(a.seen_s):
                        a.seen_s, a.still = depth.stamp_s, False
                    elif depth.stamp_s - a.seen_s >= s.still_after_s:
                        a.still = True
                    a.x_m, a.y_m = x, y
                    a.since_s = max(a.since_s, depth.stamp_s)
                    radius = self._radius(a, now_s, safety_distance_m)
            growth = s.still_growth_mps if a.still else s.peer_top_speed_mps
            discs.append(Uncertain(p.robot_id, a.x_m, a.y_m, radius, growth))
        return trusted, discs, points

    def _radius(self, a: _Anchor, now_s: float, safety_distance_m: float) -> float:
        """The disc's radius now: growing at top speed from the anchor's time (after the trust age)."""
        s = self.settings
        if a.still:
            return safety_distance_m + s.still_growth_mps * max(0.0, now_s - a.since_s)
        return safety_distance_m + s.peer_top_speed_mps * max(0.0, now_s - a.since_s - s.trust_age_s)


def _unexplained(points: Sequence[Vec2], centres: Sequence[Vec2], radius_m: float) -> list[Vec2]:
    """``points`` farther than ``radius_m`` from every centre."""
    if not centres:
        return list(points)
    r2 = radius_m * radius_m
    return [q for q in points if all((q[0] - c[0]) ** 2 + (q[1] - c[1]) ** 2 > r2 for c in centres)]


def _behind(point: Vec2, radius_m: float, own: Vec2) -> Vec2:
    """The seen surface point moved ``radius_m`` further from this robot: the seen body's
    centre lies behind the surface the camera sees."""
    dx, dy = point[0] - own[0], point[1] - own[1]
    n = math.hypot(dx, dy)
    if n < 1e-9:
        return point
    return point[0] + radius_m * dx / n, point[1] + radius_m * dy / n


def hard_obstacles(discs: Sequence[Uncertain], points: Sequence[Vec2], s: DistrustSettings) -> list[Obstacle]:
    """The uncertain discs and the remembered depth points as obstacles the safety QP never drops."""
    obs = [Obstacle(d.x_m, d.y_m, clearance_m=d.radius_m, growth_mps=d.growth_mps) for d in discs]
    obs += [Obstacle(x, y, clearance_m=s.depth_clearance_m) for x, y in points]
    return obs
