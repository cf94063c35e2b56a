"""Exact pinhole geometry of the synthetic Kinect: frames, the image of a sphere, line of sight.

Frames (all metres, radians):

* world — REP-103, z up, floor at z = 0 (``qbotd.world.scene``);
* robot — x forward, y left, z up, origin on the floor below the wheel axle (``Pose2D``);
* optical — x right, y down, z forward along the optical axis (``qbotd.core.camera``).

The robot ↔ optical step is ``qbotd.core.camera.robot_to_optical`` / ``optical_to_robot`` with the
camera's ``CameraMount``; this module only adds the planar world ↔ robot step.  The renderer, the
geometric sensor and the tests all use these functions, so "where is the ball in the image" has one
answer.

The image of a sphere under a pinhole camera is an ellipse (a conic section of the sphere's tangent
cone).  ``project_sphere`` returns that ellipse exactly: its centre — which is also the centroid of
the filled blob, what a colour-blob detector measures — its equivalent radius sqrt(area/π), its
semi-axes, and separately the projection of the sphere's centre, which lies closer to the principal
point than the blob centroid for an off-axis sphere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from qbotd.core.camera import CameraIntrinsics, CameraMount, optical_to_robot, robot_to_optical
from qbotd.core.geometry import Pose2D
from qbotd.world.scene import Box, CameraPose, Cylinder, RectRoom, Scene, Sphere

Vec3 = tuple[float, float, float]


# --------------------------------------------------------------------------------------------
# frames


def mount_of(camera: CameraPose) -> CameraMount:
    """The camera's mount on the robot (height, forward offset, tilt)."""
    return CameraMount(camera.height_m, camera.forward_m, camera.tilt_rad)


def robot_to_world(pose: Pose2D, x_m: float, y_m: float, z_m: float) -> Vec3:
    """A point in the robot frame → world frame (z is unchanged: the robot stays on the floor)."""
    wx, wy = pose.to_world(x_m, y_m)
    return wx, wy, z_m


def world_to_robot(pose: Pose2D, x_m: float, y_m: float, z_m: float) -> Vec3:
    """A point in the world frame → robot frame."""
    bx, by = pose.to_body(x_m, y_m)
    return bx, by, z_m


def world_to_optical(camera: CameraPose, x_m: float, y_m: float, z_m: float) -> Vec3:
    """A world point → the camera's optical frame (x right, y down, z forward)."""
    return robot_to_optical(mount_of(camera), *world_to_robot(camera.robot, x_m, y_m, z_m))


def optical_to_world(camera: CameraPose, x_opt: float, y_opt: float, z_opt: float) -> Vec3:
    """A point in the camera's optical frame → world frame."""
    return robot_to_world(camera.robot, *optical_to_robot(mount_of(camera), x_opt, y_opt, z_opt))


def camera_origin_world(camera: CameraPose) -> Vec3:
    """The camera's optical centre in the world frame."""
    return robot_to_world(camera.robot, camera.forward_m, 0.0, camera.height_m)


def check_camera(camera: CameraPose) -> None:
    """Raise ``ValueError`` for a camera pose no real camera can have (NaN/inf, tilt ≥ 90°):
    a caller's bug, reported instead of rendering or observing garbage."""
    values = (camera.robot.x_m, camera.robot.y_m, camera.robot.theta_rad, camera.height_m, camera.forward_m, camera.tilt_rad)
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"camera pose must be finite, got {camera}")
    if abs(camera.tilt_rad) >= math.pi / 2:
        raise ValueError(f"camera tilt must be within ±90°, got {math.degrees(camera.tilt_rad):.1f}°")


def project_point(intrinsics: CameraIntrinsics, x_opt: float, y_opt: float, z_opt: float) -> tuple[float, float] | None:
    """Pixel (u, v) of an optical-frame point, or None when it is not in front of the camera."""
    if z_opt <= 1e-9:
        return None
    return (
        intrinsics.fx_px * x_opt / z_opt + intrinsics.cx_px,
        intrinsics.fy_px * y_opt / z_opt + intrinsics.cy_px,
    )


def pixel_ray(intrinsics: CameraIntrinsics, u_px: float, v_px: float) -> Vec3:
    """Optical-frame direction of pixel (u, v), scaled so its z component is 1 (so t = depth)."""
    return (u_px - intrinsics.cx_px) / intrinsics.fx_px, (v_px - intrinsics.cy_px) / intrinsics.fy_px, 1.0


def in_image(intrinsics: CameraIntrinsics, u_px: float, v_px: float) -> bool:
    """Whether (u, v) falls on a pixel of the image (pixel centres are integers)."""
    return -0.5 <= u_px < intrinsics.width_px - 0.5 and -0.5 <= v_px < intrinsics.height_px - 0.5


# --------------------------------------------------------------------------------------------
# the image of a sphere


@dataclass(frozen=True, slots=True)
class SphereProjection:
    """The exact image of a sphere: an ellipse in pixels.

    ``u_px, v_px`` is the ellipse's centre = the centroid of the filled blob; ``radius_px`` is the
    equivalent radius sqrt(area/π).  ``center_u_px, center_v_px`` is where the sphere's centre
    projects.  ``depth_m`` is the centre's optical z; ``range_m`` the distance from the camera's
    optical centre to the sphere's centre; ``surface_z_m`` the z (Kinect depth) of the sphere's
    surface on the ray through its centre, (range − r)·z/range — the nearest point of the sphere.
    """

    u_px: float
    v_px: float
    radius_px: float
    area_px: float
    semi_major_px: float
    semi_minor_px: float
    angle_rad: float
    """Orientation of the major axis, from +u towards +v."""
    center_u_px: float
    center_v_px: float
    depth_m: float
    range_m: float
    surface_z_m: float


def project_sphere(intrinsics: CameraIntrinsics, center_opt: Vec3, radius_m: float) -> SphereProjection | None:
    """Exact pinhole image of a sphere given in the optical frame; None unless it lies entirely in
    front of the camera (z > r), when the image is a bounded ellipse.

    With C the centre, D = |C| and k = D² − r², a normalised image point x = (x, y, 1) sees the
    sphere iff (x·C)² ≥ k·|x|² (the tangent cone).  That is the conic xᵀAx + 2qᵀx + c = 0 with
    A = C₂C₂ᵀ − k·I, q = C_z·C₂, c = C_z² − k; its centre is −A⁻¹q and its area π|m|/√det A with
    m = x₀ᵀAx₀ − c (the constant after completing the square).
    """
    cx, cy, cz = center_opt
    r = radius_m
    if cz <= r or r <= 0.0:
        return None
    d2 = cx * cx + cy * cy + cz * cz
    k = d2 - r * r
    a11, a12, a22 = cx * cx - k, cx * cy, cy * cy - k
    q1, q2 = cz * cx, cz * cy
    c0 = cz * cz - k
    det = a11 * a22 - a12 * a12
    x0 = -(a22 * q1 - a12 * q2) / det
    y0 = -(-a12 * q1 + a11 * q2) / det
    m = a11 * x0 * x0 + 2 * a12 * x0 * y0 + a22 * y0 * y0 - c0
    # Semi-axes in normalised coordinates: (x−x0)ᵀ(A/m)(x−x0) = 1, eigenvalues of A/m.
    tr = (a11 + a22) / m
    dt = det / (m * m)
    disc = math.sqrt(max(tr * tr / 4 - dt, 0.0))
    lam_small, lam_big = tr / 2 - disc, tr / 2 + disc
    fx, fy = intrinsics.fx_px, intrinsics.fy_px
    # Major axis of the normalised ellipse: eigenvector of the small eigenvalue; it points along
    # the radial direction (C₂).  Pixel scaling fx ≠ fy would skew it; Kinect intrinsics are square.
    angle = math.atan2(cy * fy, cx * fx) if (cx or cy) else 0.0
    semi_major = math.sqrt(1.0 / lam_small) * math.sqrt(fx * fy)
    semi_minor = math.sqrt(1.0 / lam_big) * math.sqrt(fx * fy)
    area_px = math.pi * abs(m) / math.sqrt(det) * fx * fy
    rng = math.sqrt(d2)
    return SphereProjection(
        u_px=fx * x0 + intrinsics.cx_px,
        v_px=fy * y0 + intrinsics.cy_px,
        radius_px=math.sqrt(area_px / math.pi),
        area_px=area_px,
        semi_major_px=semi_major,
        semi_minor_px=semi_minor,
        angle_rad=angle,
        center_u_px=fx * cx / cz + intrinsics.cx_px,
        center_v_px=fy * cy / cz + intrinsics.cy_px,
        depth_m=cz,
        range_m=rng,
        surface_z_m=(rng - r) * cz / rng,
    )


def project_world_sphere(intrinsics: CameraIntrinsics, camera: CameraPose, sphere: Sphere) -> SphereProjection | None:
    """``project_sphere`` for a scene sphere seen from ``camera``."""
    return project_sphere(intrinsics, world_to_optical(camera, sphere.x_m, sphere.y_m, sphere.z_m), sphere.radius_m)


# --------------------------------------------------------------------------------------------
# line of sight


def _clip_interval(lo: float, hi: float, p: float, d: float, a: float, b: float) -> tuple[float, float]:
    """Narrow [lo, hi] to the parameters s where a ≤ p + s·d ≤ b."""
    if abs(d) < 1e-12:
        return (lo, hi) if a <= p <= b else (1.0, 0.0)
    s1, s2 = (a - p) / d, (b - p) / d
    if s1 > s2:
        s1, s2 = s2, s1
    return max(lo, s1), min(hi, s2)


def _segment_hits_cylinder(p0: Vec3, p1: Vec3, cyl: Cylinder) -> bool:
    dx, dy, dz = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
    ox, oy = p0[0] - cyl.x_m, p0[1] - cyl.y_m
    a = dx * dx + dy * dy
    c = ox * ox + oy * oy - cyl.radius_m**2
    if a < 1e-18:
        lo, hi = (0.0, 1.0) if c <= 0 else (1.0, 0.0)
    else:
        b = ox * dx + oy * dy
        disc = b * b - a * c
        if disc < 0:
            return False
        sq = math.sqrt(disc)
        lo, hi = max(0.0, (-b - sq) / a), min(1.0, (-b + sq) / a)
    lo, hi = _clip_interval(lo, hi, p0[2], dz, 0.0, cyl.height_m)
    return lo <= hi


def _segment_hits_box(p0: Vec3, p1: Vec3, box: Box) -> bool:
    c, s = math.cos(box.yaw_rad), math.sin(box.yaw_rad)
    rx, ry = p0[0] - box.x_m, p0[1] - box.y_m
    ox, oy = c * rx + s * ry, -s * rx + c * ry
    dx0, dy0 = p1[0] - p0[0], p1[1] - p0[1]
    dx, dy = c * dx0 + s * dy0, -s * dx0 + c * dy0
    lo, hi = _clip_interval(0.0, 1.0, ox, dx, -box.size_x_m / 2, box.size_x_m / 2)
    lo, hi = _clip_interval(lo, hi, oy, dy, -box.size_y_m / 2, box.size_y_m / 2)
    lo, hi = _clip_interval(lo, hi, p0[2], p1[2] - p0[2], 0.0, box.height_m)
    return lo <= hi


def _segment_hits_sphere(p0: Vec3, p1: Vec3, sph: Sphere) -> bool:
    d = (p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2])
    o = (p0[0] - sph.x_m, p0[1] - sph.y_m, p0[2] - sph.z_m)
    a = d[0] ** 2 + d[1] ** 2 + d[2] ** 2
    s = 0.0 if a < 1e-18 else min(1.0, max(0.0, -(o[0] * d[0] + o[1] * d[1] + o[2] * d[2]) / a))
    closest = [o[i] + s * d[i] for i in range(3)]
    return math.fsum(v * v for v in closest) < sph.radius_m**2


def _segment_crosses_room(p0: Vec3, p1: Vec3, scene: Scene) -> bool:
    room = scene.room
    if room is None:
        return False
    if (room.min_x_m < p0[0] < room.max_x_m and room.min_x_m < p1[0] < room.max_x_m
            and room.min_y_m < p0[1] < room.max_y_m and room.min_y_m < p1[1] < room.max_y_m):
        return False  # both ends strictly inside the (convex) room: no wall plane lies between them
    return _crosses_room_walls(p0, p1, room)


def _crosses_room_walls(p0: Vec3, p1: Vec3, room: RectRoom) -> bool:
    """The segment meets one of the four walls (below their top) strictly between its ends."""
    for axis, value, lo_b, hi_b in (
        (0, room.min_x_m, room.min_y_m, room.max_y_m),
        (0, room.max_x_m, room.min_y_m, room.max_y_m),
        (1, room.min_y_m, room.min_x_m, room.max_x_m),
        (1, room.max_y_m, room.min_x_m, room.max_x_m),
    ):
        d = p1[axis] - p0[axis]
        if abs(d) < 1e-12:
            continue
        s = (value - p0[axis]) / d
        if not 0.0 < s < 1.0:
            continue
        other = p0[1 - axis] + s * (p1[1 - axis] - p0[1 - axis])
        z = p0[2] + s * (p1[2] - p0[2])
        if lo_b <= other <= hi_b and 0.0 <= z <= room.height_m:
            return True
    return False


def _segment_crosses_chamber(p0: Vec3, p1: Vec3, scene: Scene) -> bool:
    ch = scene.chamber
    if ch is None:
        return False
    dx, dy = p1[0] - p0[0], p1[1] - p0[1]
    ox, oy = p0[0] - ch.x_m, p0[1] - ch.y_m
    a = dx * dx + dy * dy
    if a < 1e-18:
        return False
    b = ox * dx + oy * dy
    c = ox * ox + oy * oy - ch.radius_m**2
    disc = b * b - a * c
    if disc < 0:
        return False
    sq = math.sqrt(disc)
    for s in ((-b - sq) / a, (-b + sq) / a):
        if 0.0 < s < 1.0 and 0.0 <= p0[2] + s * (p1[2] - p0[2]) <= ch.height_m:
            return True
    return False


def line_of_sight_blocker(scene: Scene, p0: Vec3, p1: Vec3, ignore: Sphere | None = None) -> str | None:
    """What blocks the straight segment p0 → p1 (world frame): "cylinder", "box", "wall",
    "sphere", or None when the view is clear.  ``ignore`` is the sphere being looked at."""
    for cyl in scene.cylinders:
        if _segment_hits_cylinder(p0, p1, cyl):
            return "cylinder"
    for box in scene.boxes:
        if _segment_hits_box(p0, p1, box):
            return "box"
    if _segment_crosses_room(p0, p1, scene) or _segment_crosses_chamber(p0, p1, scene):
        return "wall"
    for sph in scene.spheres:
        if sph is not ignore and _segment_hits_sphere(p0, p1, sph):
            return "sphere"
    return None


# Sample points on the visible disc of a sphere: (fractional radius, weight = share of disc area).
_RINGS: tuple[tuple[float, int, float], ...] = ((0.0, 1, 0.0625), (0.5, 8, 0.5), (0.88, 8, 0.4375))


def _disc_samples() -> tuple[tuple[float, float, float, float], ...]:
    """Each sample as (a, b, n, weight): the point a·e1 + b·e2 − n·ŵ on the unit sphere's
    camera-facing hemisphere (ŵ the view direction) and the share of the disc it stands for."""
    out = []
    for rho, count, weight in _RINGS:
        for i in range(count):
            phi = 2 * math.pi * i / count
            out.append((rho * math.cos(phi), rho * math.sin(phi), math.sqrt(max(1.0 - rho * rho, 0.0)), weight / count))
    return tuple(out)


_SAMPLES = _disc_samples()


@dataclass(frozen=True, slots=True)
class SphereVisibility:
    """How much of a sphere the camera sees, estimated from 17 sample rays over its visible disc
    (weighted by the disc area each represents).

    ``in_image_fraction``: share of the disc that falls inside the image; ``visible_fraction``:
    share that is inside the image and not hidden by another object; ``blocker``: what hides the
    most-hidden part ("" if nothing); ``visible_u_px, visible_v_px``: area-weighted mean pixel of
    the visible samples (NaN if none) — approximates the centroid of a partly hidden blob.
    """

    projection: SphereProjection | None
    in_image_fraction: float
    visible_fraction: float
    blocker: str
    visible_u_px: float
    visible_v_px: float


def sphere_visibility(intrinsics: CameraIntrinsics, camera: CameraPose, scene: Scene, sphere: Sphere) -> SphereVisibility:
    """Project ``sphere`` and check which parts of it are in the image and in line of sight."""
    return sphere_visibility_of(intrinsics, camera, scene, sphere, project_world_sphere(intrinsics, camera, sphere))


def sphere_visibility_of(
    intrinsics: CameraIntrinsics, camera: CameraPose, scene: Scene, sphere: Sphere, proj: SphereProjection | None
) -> SphereVisibility:
    """:func:`sphere_visibility` for a caller that already has the sphere's projection ``proj``
    (``project_world_sphere(intrinsics, camera, sphere)``)."""
    if proj is None:
        return SphereVisibility(None, 0.0, 0.0, "", math.nan, math.nan)
    cam = camera_origin_world(camera)
    cx, cy, cz = sphere.x_m, sphere.y_m, sphere.z_m
    scene = _occluder_candidates(scene, cam, sphere)
    if _clearly_whole(intrinsics, proj, scene, cam, sphere):
        return SphereVisibility(proj, 1.0, 1.0, "", proj.u_px, proj.v_px)
    w0, w1, w2 = cx - cam[0], cy - cam[1], cz - cam[2]
    dist = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    wn = (w0 / dist, w1 / dist, w2 / dist)
    # Any unit vector not parallel to the view direction gives a basis of its normal plane.
    ref = (0.0, 0.0, 1.0) if abs(wn[2]) < 0.9 else (1.0, 0.0, 0.0)
    e1 = _normalise(_cross(wn, ref))
    e2 = _cross(wn, e1)
    # world → optical (``world_to_optical``) written out once for the 17 samples
    pose = camera.robot
    px0, py0 = pose.x_m, pose.y_m
    pc, ps = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
    tc, ts = math.cos(camera.tilt_rad), math.sin(camera.tilt_rad)
    fwd, height = camera.forward_m, camera.height_m
    fx, fy, ccx, ccy = intrinsics.fx_px, intrinsics.fy_px, intrinsics.cx_px, intrinsics.cy_px
    u_hi, v_hi = intrinsics.width_px - 0.5, intrinsics.height_px - 0.5
    reach = sphere.radius_m - 1e-3  # nudged 1 mm off the surface towards the camera
    in_img = vis = 0.0
    su = sv = 0.0
    blockers: dict[str, float] = {}
    for a, b, n, wgt in _SAMPLES:
        x = cx + reach * (a * e1[0] + b * e2[0] - n * wn[0])
        y = cy + reach * (a * e1[1] + b * e2[1] - n * wn[1])
        z = cz + reach * (a * e1[2] + b * e2[2] - n * wn[2])
        dx, dy = x - px0, y - py0
        forward = (pc * dx + ps * dy) - fwd
        up = z - height
        z_opt = tc * forward - ts * up
        if z_opt <= 1e-9:
            continue
        u = fx * -(-ps * dx + pc * dy) / z_opt + ccx
        v = fy * (-ts * forward - tc * up) / z_opt + ccy
        if not (-0.5 <= u < u_hi and -0.5 <= v < v_hi):
            continue
        in_img += wgt
        blocker = line_of_sight_blocker(scene, cam, (x, y, z), ignore=sphere)
        if blocker is None:
            vis += wgt
            su += wgt * u
            sv += wgt * v
        else:
            blockers[blocker] = blockers.get(blocker, 0.0) + wgt
    worst = max(blockers, key=lambda k: blockers[k]) if blockers else ""
    return SphereVisibility(
        proj,
        in_img,
        vis,
        worst,
        su / vis if vis > 0 else math.nan,
        sv / vis if vis > 0 else math.nan,
    )


def _near_segment(ax: float, ay: float, bx: float, by: float, px: float, py: float, reach: float) -> bool:
    """Whether (px, py) lies within ``reach`` of the planar segment a → b."""
    dx, dy = bx - ax, by - ay
    den = dx * dx + dy * dy
    s = 0.0 if den < 1e-18 else min(1.0, max(0.0, ((px - ax) * dx + (py - ay) * dy) / den))
    return math.hypot(ax + s * dx - px, ay + s * dy - py) < reach


def _clearly_whole(intrinsics: CameraIntrinsics, proj: SphereProjection, scene: Scene, cam: Vec3, sphere: Sphere) -> bool:
    """Fast path: the whole ellipse is inside the image, no object is near the line of sight and
    camera and ball are both inside the (convex) room and chamber — nothing can hide any of it."""
    reach = proj.semi_major_px + 1.0
    if not (reach - 0.5 <= proj.u_px <= intrinsics.width_px - 0.5 - reach and reach - 0.5 <= proj.v_px <= intrinsics.height_px - 0.5 - reach):
        return False
    if scene.cylinders or scene.boxes or len(scene.spheres) > 1:
        return False
    r = sphere.radius_m
    if scene.room is not None:
        room = scene.room
        for x, y, m in ((cam[0], cam[1], 0.0), (sphere.x_m, sphere.y_m, r)):
            if not (room.min_x_m + m < x < room.max_x_m - m and room.min_y_m + m < y < room.max_y_m - m):
                return False
    if scene.chamber is not None:
        ch = scene.chamber
        for x, y, m in ((cam[0], cam[1], 0.0), (sphere.x_m, sphere.y_m, r)):
            if math.hypot(x - ch.x_m, y - ch.y_m) >= ch.radius_m - m:
                return False
    return True


def _occluder_candidates(scene: Scene, cam: Vec3, sphere: Sphere) -> Scene:
    """The scene reduced to objects that can possibly cut a line of sight to ``sphere``: those
    whose footprint comes within the ball's radius of the planar camera → ball segment."""
    ax, ay, bx, by, r = cam[0], cam[1], sphere.x_m, sphere.y_m, sphere.radius_m
    return Scene(
        spheres=tuple(s for s in scene.spheres if s is sphere or _near_segment(ax, ay, bx, by, s.x_m, s.y_m, s.radius_m + r)),
        cylinders=tuple(c for c in scene.cylinders if _near_segment(ax, ay, bx, by, c.x_m, c.y_m, c.radius_m + r)),
        boxes=tuple(b for b in scene.boxes if _near_segment(ax, ay, bx, by, b.x_m, b.y_m, 0.5 * math.hypot(b.size_x_m, b.size_y_m) + r)),
        room=scene.room,
        chamber=scene.chamber,
    )


def _cross(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float]:
    return a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]


def _normalise(v: tuple[float, float, float]) -> tuple[float, float, float]:
    n = math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
    return v[0] / n, v[1] / n, v[2] / n
