"""The 3D view of a run: robots, target, estimates, encirclement circles and the room as
``foxglove.SceneUpdate`` entities, rebuilt from the telemetry stream itself.

A :class:`WorldView` watches the records a sink receives (``/<robot>/pose``, ``/<robot>/estimate``,
``/<robot>/target``, ``/world/target``, ``/world/scene``) and, at most ``rate_hz`` times per second
of the run's clock, produces one SceneUpdate with every entity.  Entities are in the ``world``
frame (REP-103, z up).  Runs on a sink's writer thread.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CubePrimitive,
    CylinderPrimitive,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Vector3,
)

from qbotd.telemetry import sink
from qbotd.telemetry.convert import WORLD_FRAME, timestamp, yaw_quaternion
from qbotd.world.scene import Scene

SCENE_TOPIC = "/viz/scene"
ROBOT_DIAMETER_M = 0.35
ROBOT_HEIGHT_M = 0.30
TARGET_DIAMETER_M = 0.24


def _rgba(r: float, g: float, b: float, a: float = 1.0) -> Color:
    return Color(r=r, g=g, b=b, a=a)


def _pose(x: float, y: float, z: float = 0.0, yaw: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=yaw_quaternion(yaw))


def _num(payload: Mapping[str, Any], key: str) -> float | None:
    value = payload.get(key)
    if isinstance(value, (int, float)) and math.isfinite(value):
        return float(value)
    return None


@dataclass
class _Point:
    x_m: float
    y_m: float


def scene_payload(scene: Scene) -> dict[str, Any]:
    """A ``Scene`` (static geometry) as the payload of a ``/world/scene`` record, which the 3D view
    draws and ``qbotd plot`` uses for the chamber wall or room."""
    out: dict[str, Any] = {
        "boxes": [
            {"x_m": b.x_m, "y_m": b.y_m, "size_x_m": b.size_x_m, "size_y_m": b.size_y_m,
             "height_m": b.height_m, "yaw_rad": b.yaw_rad, "color": list(b.color)}
            for b in scene.boxes
        ],
        "spheres": [
            {"x_m": s.x_m, "y_m": s.y_m, "z_m": s.z_m, "radius_m": s.radius_m, "color": list(s.color),
             "is_target": s.is_target}
            for s in scene.spheres
        ],
    }
    if scene.room is not None:
        r = scene.room
        out["room"] = {"min_x_m": r.min_x_m, "min_y_m": r.min_y_m, "max_x_m": r.max_x_m,
                       "max_y_m": r.max_y_m, "height_m": r.height_m}
    if scene.chamber is not None:
        c = scene.chamber
        out["chamber"] = {"x_m": c.x_m, "y_m": c.y_m, "radius_m": c.radius_m, "height_m": c.height_m}
    return out


def _circle(x: float, y: float, radius: float, color: Color, segments: int = 64) -> LinePrimitive:
    pts = [
        Point3(x=x + radius * math.cos(2 * math.pi * i / segments), y=y + radius * math.sin(2 * math.pi * i / segments), z=0.01)
        for i in range(segments)
    ]
    return LinePrimitive(type=LinePrimitiveLineType.LineLoop, pose=_pose(0, 0), thickness=0.02, points=pts, color=color)


class WorldView:
    """Latest state of everything drawable, and the SceneUpdate built from it."""

    def __init__(self, encircle_radius_m: float | None = None, rate_hz: float = 10.0) -> None:
        self.encircle_radius_m = encircle_radius_m
        self._period_s = 1.0 / rate_hz if rate_hz > 0 else 0.0
        self._robots: dict[str, tuple[float, float, float]] = {}
        self._estimates: dict[str, tuple[float, float, float]] = {}
        self._seen: dict[str, _Point | None] = {}
        self._target: _Point | None = None
        self._geometry: Mapping[str, Any] = {}
        self._dirty = False
        self._last_emit_s = -math.inf

    def observe(self, topic: str, payload: Mapping[str, Any]) -> None:
        """Take note of one record (ignores what the view does not draw)."""
        parts = topic.strip("/").split("/")
        if len(parts) != 2:
            return
        owner, suffix = parts
        if owner == "world":
            if suffix == "target":
                x, y = _num(payload, "x_m"), _num(payload, "y_m")
                if x is not None and y is not None:
                    self._target, self._dirty = _Point(x, y), True
            elif suffix == "scene":
                self._geometry, self._dirty = payload, True
            return
        if suffix == sink.POSE:
            x, y, th = _num(payload, "x_m"), _num(payload, "y_m"), _num(payload, "theta_rad")
            if x is not None and y is not None:
                self._robots[owner], self._dirty = (x, y, th or 0.0), True
        elif suffix == sink.ESTIMATE:
            x, y = _num(payload, "x_m"), _num(payload, "y_m")
            if x is not None and y is not None:
                self._estimates[owner] = (x, y, _num(payload, "std_m") or 0.0)
                self._dirty = True
        elif suffix == sink.TARGET:
            pose = self._robots.get(owner)
            x, y = _num(payload, "x_m"), _num(payload, "y_m")
            if payload.get("detected") and pose is not None and x is not None and y is not None:
                c, s = math.cos(pose[2]), math.sin(pose[2])
                self._seen[owner] = _Point(pose[0] + c * x - s * y, pose[1] + s * x + c * y)
            else:
                self._seen[owner] = None
            self._dirty = True

    def due(self, stamp_s: float) -> bool:
        """Whether a new SceneUpdate should be emitted at ``stamp_s`` (something changed, and the
        last one is at least one period old)."""
        return self._dirty and (stamp_s - self._last_emit_s >= self._period_s or stamp_s < self._last_emit_s)

    def build(self, stamp_s: float) -> SceneUpdate:
        self._dirty = False
        self._last_emit_s = stamp_s
        ts = timestamp(stamp_s)
        entities = [self._robot_entity(ts, rid, pose) for rid, pose in sorted(self._robots.items())]
        if self._target is not None:
            entities.append(self._ball(ts, "target", self._target, _rgba(1.0, 0.85, 0.0)))
        for rid, point in sorted(self._seen.items()):
            if point is not None:
                entities.append(self._ball(ts, f"seen/{rid}", point, _rgba(0.2, 1.0, 0.2, 0.6), 0.12))
        for rid, (x, y, std) in sorted(self._estimates.items()):
            entities.append(self._estimate_entity(ts, rid, x, y, std))
        entities.extend(self._geometry_entities(ts))
        return SceneUpdate(entities=entities)

    def _robot_entity(self, ts: Any, rid: str, pose: tuple[float, float, float]) -> SceneEntity:
        x, y, th = pose
        body = CylinderPrimitive(
            pose=_pose(x, y, ROBOT_HEIGHT_M / 2, th),
            size=Vector3(x=ROBOT_DIAMETER_M, y=ROBOT_DIAMETER_M, z=ROBOT_HEIGHT_M),
            bottom_scale=1.0, top_scale=1.0, color=_rgba(0.2, 0.4, 0.9, 0.9),
        )
        heading = ArrowPrimitive(
            pose=_pose(x, y, ROBOT_HEIGHT_M + 0.02, th), shaft_length=0.25, shaft_diameter=0.03,
            head_length=0.08, head_diameter=0.07, color=_rgba(1.0, 1.0, 1.0),
        )
        label = TextPrimitive(
            pose=_pose(x, y, ROBOT_HEIGHT_M + 0.25), billboard=True, font_size=14.0, scale_invariant=True,
            color=_rgba(1.0, 1.0, 1.0), text=rid,
        )
        return SceneEntity(timestamp=ts, frame_id=WORLD_FRAME, id=f"robot/{rid}", cylinders=[body], arrows=[heading], texts=[label])

    def _ball(self, ts: Any, eid: str, p: _Point, color: Color, diameter: float = TARGET_DIAMETER_M) -> SceneEntity:
        sphere = SpherePrimitive(pose=_pose(p.x_m, p.y_m, diameter / 2), size=Vector3(x=diameter, y=diameter, z=diameter), color=color)
        return SceneEntity(timestamp=ts, frame_id=WORLD_FRAME, id=eid, spheres=[sphere])

    def _estimate_entity(self, ts: Any, rid: str, x: float, y: float, std: float) -> SceneEntity:
        d = max(2.0 * std, 0.05)
        spheres = [SpherePrimitive(pose=_pose(x, y, 0.12), size=Vector3(x=d, y=d, z=0.05), color=_rgba(1.0, 0.3, 0.1, 0.5))]
        lines = []
        if self.encircle_radius_m:
            lines.append(_circle(x, y, self.encircle_radius_m, _rgba(1.0, 0.5, 0.0, 0.8)))
        return SceneEntity(timestamp=ts, frame_id=WORLD_FRAME, id=f"estimate/{rid}", spheres=spheres, lines=lines)

    def _geometry_entities(self, ts: Any) -> list[SceneEntity]:
        out: list[SceneEntity] = []
        grey = _rgba(0.75, 0.75, 0.78, 0.6)
        room = self._geometry.get("room")
        if isinstance(room, Mapping):
            out.append(SceneEntity(timestamp=ts, frame_id=WORLD_FRAME, id="world/room", cubes=room_walls(room, grey)))
        chamber = self._geometry.get("chamber")
        if isinstance(chamber, Mapping):
            x, y, r = (_num(chamber, k) for k in ("x_m", "y_m", "radius_m"))
            if x is not None and y is not None and r is not None:
                out.append(SceneEntity(timestamp=ts, frame_id=WORLD_FRAME, id="world/chamber", lines=[_circle(x, y, r, grey, 128)]))
        cubes = []
        for box in self._geometry.get("boxes", ()) or ():
            vals = [_num(box, k) for k in ("x_m", "y_m", "size_x_m", "size_y_m", "height_m")]
            if all(v is not None for v in vals):
                bx, by, sx, sy, h = (float(v or 0.0) for v in vals)
                cubes.append(CubePrimitive(pose=_pose(bx, by, h / 2, _num(box, "yaw_rad") or 0.0), size=Vector3(x=sx, y=sy, z=h), color=_rgba(0.6, 0.45, 0.3, 0.9)))
        if cubes:
            out.append(SceneEntity(timestamp=ts, frame_id=WORLD_FRAME, id="world/boxes", cubes=cubes))
        return out


def room_walls(room: Mapping[str, Any], color: Color, thickness_m: float = 0.05) -> list[CubePrimitive]:
    """Four thin wall boxes around an axis-aligned room payload."""
    x0, y0 = float(room["min_x_m"]), float(room["min_y_m"])
    x1, y1 = float(room["max_x_m"]), float(room["max_y_m"])
    h = float(room.get("height_m", 1.0))
    cx, cy, w, d = (x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0
    specs = [(cx, y0, w, thickness_m), (cx, y1, w, thickness_m), (x0, cy, thickness_m, d), (x1, cy, thickness_m, d)]
    return [CubePrimitive(pose=_pose(x, y, h / 2), size=Vector3(x=sx, y=sy, z=h), color=color) for x, y, sx, sy in specs]
