"""A geometric sensor model: what vision would report, computed from scene geometry, no pixels.

``GeometricSensor.observe`` gives the ``TargetObservation`` the vision pipeline would produce on a
rendered frame — detected if enough of the ball is in the field of view, not hidden by robots,
boxes, walls or other balls, and big enough; with a range (and robot-frame position) only when its
surface is within the Kinect's 0.5–4 m depth range, like vision, which still finds the ball by
colour but reports range NaN — with seeded noise of the size vision shows on rendered frames.  ``obstacles`` gives the
``ObstacleReport`` the depth-based obstacle detector would give, from a planar ray cast.  This
is how ``qbotd sim`` runs many robots faster than real time with rendering off.

All geometry comes from ``qbotd.world.projection`` (the same exact sphere projection the renderer
is tested against) and ``qbotd.core.camera``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from qbotd.core.camera import CameraIntrinsics, CameraMount, optical_to_robot, sphere_centre_pixel
from qbotd.core.geometry import Pose2D
from qbotd.core.observation import ObstacleReport, Perception, TargetObservation
from qbotd.perception.settings import VisionSettings
from qbotd.world.projection import (
    SphereProjection,
    check_camera,
    pixel_ray,
    project_world_sphere,
    sphere_visibility_of,
)
from qbotd.world.scene import CameraPose, Scene, Sphere

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class SensorNoise:
    """Noise and limits of the geometric sensor.

    Defaults are the errors the vision pipeline (``qbotd.perception.pipeline``) shows on frames
    from ``Renderer`` with ``KinectNoise.realistic()`` at 0.8–3.5 m (measured, see
    docs/render.md "geometric sensor"): centroid σ ≈ 0.05 px, apparent radius σ ≈ 0.5 px, range
    σ = ``range_sigma_m`` + ``range_sigma_per_m2``·range² (≈ 3–6 mm).  The position follows
    from the noisy centroid's ray and the noisy range, as in vision.  Real images are noisier:
    raise these to taste.
    """

    centroid_sigma_px: float = 0.05
    radius_sigma_px: float = 0.5
    range_sigma_m: float = 0.003
    range_sigma_per_m2: float = 0.0002
    obstacle_range_sigma_per_m2: float = 0.002
    """Kinect depth noise on obstacle points: σ = this·z² (m)."""
    miss_probability: float = 0.0
    """Chance that a visible target is not detected (e.g. motion blur, glare)."""
    min_range_m: float = 0.5
    max_range_m: float = 4.0
    """Depth range: outside it the ball is still detected by colour, without range (as vision)."""
    no_depth_confidence_factor: float = 0.7
    """Confidence multiplier when the ball has no depth reading (vision's NO_DEPTH_FACTOR)."""
    min_area_px: float = 20.0
    min_visible_fraction: float = 0.25
    """Share of the ball's disc that must be in the image and unoccluded to be detected."""

    def __post_init__(self) -> None:
        for name in ("centroid_sigma_px", "radius_sigma_px", "range_sigma_m", "range_sigma_per_m2", "obstacle_range_sigma_per_m2", "min_area_px"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.min_range_m < self.max_range_m:
            raise ValueError(f"need 0 <= min_range_m < max_range_m, got {self.min_range_m}, {self.max_range_m}")
        for name in ("miss_probability", "min_visible_fraction", "no_depth_confidence_factor"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")

    @classmethod
    def ideal(cls) -> SensorNoise:
        """Exact geometry, still with the Kinect's range limits and the detection rules."""
        return cls(0.0, 0.0, 0.0, 0.0, 0.0)


class GeometricSensor:
    """The synthetic Kinect + vision pipeline as geometry: observations without rendering.

    ``mount`` is where the camera sits on the robot; ``observe`` uses the mount of the
    ``CameraPose`` it is given (the world builds it from the same mount), ``observe_robot`` builds
    that pose from a robot pose.  Same seed and same calls → same observations.
    """

    def __init__(
        self,
        intrinsics: CameraIntrinsics,
        mount: CameraMount,
        noise: SensorNoise | None = None,
        seed: int = 0,
        vision: VisionSettings | None = None,
        robot_radius_m: float = 0.175,
        obstacle_rays: int = 64,
    ) -> None:
        if obstacle_rays < 2:
            raise ValueError(f"obstacle_rays must be >= 2, got {obstacle_rays}")
        self.intrinsics = intrinsics
        self.mount = mount
        self.noise = SensorNoise() if noise is None else noise
        self.vision = VisionSettings() if vision is None else vision
        self.robot_radius_m = robot_radius_m
        self._rng = np.random.default_rng([seed, 0x5E5])
        self._seq = 0
        half_fov = math.atan(max(intrinsics.cx_px, intrinsics.width_px - 1 - intrinsics.cx_px) / intrinsics.fx_px)
        # One planar ray per sampled image column, left to right.
        cols = np.linspace(0.0, intrinsics.width_px - 1.0, obstacle_rays)
        self._ray_tan = -(cols - intrinsics.cx_px) / intrinsics.fx_px  # tan(bearing), positive left
        self._ray_bearing = np.arctan(self._ray_tan)
        self._max_tan = float(np.max(np.abs(self._ray_tan)))
        self._edge_sec = math.sqrt(1.0 + self._max_tan**2)  # 1 / cos of the widest ray's bearing
        n = self.vision.obstacle_sectors
        edges = np.linspace(half_fov, -half_fov, n + 1)
        self.sector_bearings_rad = tuple(float(0.5 * (edges[i] + edges[i + 1])) for i in range(n))
        self._sector_of_ray = np.clip(((half_fov - self._ray_bearing) / (2 * half_fov) * n).astype(np.intp), 0, n - 1)
        self._vhalf_up = math.atan(intrinsics.cy_px / intrinsics.fy_px)
        self._vhalf_down = math.atan((intrinsics.height_px - 1 - intrinsics.cy_px) / intrinsics.fy_px)

    def camera_pose(self, robot: Pose2D) -> CameraPose:
        """The camera pose of a robot at ``robot`` with this sensor's mount."""
        return CameraPose.on(robot, self.mount)

    def observe_robot(self, scene: Scene, robot: Pose2D, stamp_s: float) -> TargetObservation:
        """``observe`` from a robot pose."""
        return self.observe(scene, self.camera_pose(robot), stamp_s)

    # ------------------------------------------------------------------------------- target

    def observe(self, scene: Scene, camera: CameraPose, stamp_s: float) -> TargetObservation:
        """The target as the vision pipeline would report it in a frame taken from ``camera``
        (``ValueError`` for a non-finite camera pose)."""
        check_camera(camera)
        target = next((s for s in scene.spheres if s.is_target), None)
        if target is None:
            return TargetObservation.missing(stamp_s, "no target in the scene")
        return self._observe_sphere(scene, camera, target, stamp_s)

    def _observe_sphere(self, scene: Scene, camera: CameraPose, target: Sphere, stamp_s: float) -> TargetObservation:
        nz = self.noise
        intr = self.intrinsics
        projection = project_world_sphere(intr, camera, target)
        if nz.min_visible_fraction > 0.0 and _clearly_outside_image(intr, projection):
            return TargetObservation.missing(stamp_s, "target outside the field of view")
        vis = sphere_visibility_of(intr, camera, _near_sight_line(scene, camera, target), target, projection)
        proj = vis.projection
        if proj is None:
            return TargetObservation.missing(stamp_s, "target behind the camera")
        if vis.in_image_fraction < nz.min_visible_fraction:
            return TargetObservation.missing(stamp_s, "target outside the field of view")
        if vis.visible_fraction < nz.min_visible_fraction:
            return TargetObservation.missing(stamp_s, f"target occluded by a {vis.blocker or 'nearer object'}")
        area = proj.area_px * vis.visible_fraction
        if area < nz.min_area_px:
            return TargetObservation.missing(stamp_s, f"target too small ({area:.0f} px < {nz.min_area_px:g} px)")
        e = self._rng.standard_normal(5).tolist()
        if nz.miss_probability > 0 and self._rng.random() < nz.miss_probability:
            return TargetObservation.missing(stamp_s, "target missed (simulated detection failure)")
        whole = vis.visible_fraction > 0.999
        u0 = proj.u_px if whole else vis.visible_u_px
        v0 = proj.v_px if whole else vis.visible_v_px
        du, dv = nz.centroid_sigma_px * e[0], nz.centroid_sigma_px * e[1]
        u, v = u0 + du, v0 + dv
        # Vision keeps a partly hidden ball's full width, so its radius is the whole ellipse's.
        radius = max(0.5, proj.radius_px + nz.radius_sigma_px * e[2])
        if self.vision.method == "learned":
            # The verifier sees a ball in a window of it: half of one is as good as all of it.
            confidence = min(1.0, 2.0 * vis.visible_fraction)
        else:  # the scored method's shape × size confidence
            confidence = min(1.0, vis.visible_fraction) * min(1.0, area / (5.0 * nz.min_area_px))
        rng_noisy = x_m = y_m = math.nan
        if nz.min_range_m <= proj.surface_z_m <= nz.max_range_m:
            rng = proj.range_m
            rng_noisy = max(1e-3, rng + (nz.range_sigma_m + nz.range_sigma_per_m2 * rng * rng) * e[3])
            # Position as vision computes it: the ray through the blob centroid corrected to the
            # sphere centre's projection (``sphere_centre_pixel``), at the range.
            rx, ry, rz = pixel_ray(intr, *sphere_centre_pixel(intr, u, v, target.radius_m, rng_noisy))
            scale = rng_noisy / math.sqrt(rx * rx + ry * ry + rz * rz)
            mount = CameraMount(camera.height_m, camera.forward_m, camera.tilt_rad)
            x_m, y_m, _ = optical_to_robot(mount, rx * scale, ry * scale, rz * scale)
        else:
            confidence *= nz.no_depth_confidence_factor  # seen by colour, no depth reading
        return TargetObservation(
            detected=True,
            stamp_s=stamp_s,
            u_px=u,
            v_px=v,
            radius_px=radius,
            bearing_rad=intr.bearing_rad(u),
            range_m=rng_noisy,
            x_m=x_m,
            y_m=y_m,
            confidence=confidence,
        )

    # ------------------------------------------------------------------------------- obstacles

    def obstacles(self, scene: Scene, camera: CameraPose, stamp_s: float) -> ObstacleReport:
        """Nearest obstacle in the driving corridor and free sectors, as the depth-based detector
        (``qbotd.perception.obstacles``) would report them: obstacle points are the first surfaces
        the depth camera sees along each of ``obstacle_rays`` planar rays across the field of view
        (robots, boxes, walls, balls other than the target; the floor is not an obstacle), if
        their depth is within the Kinect's range and part of them lies between the floor margin
        and the maximum obstacle height.  ``nearest_m`` is their x ahead of the robot's centre,
        sectors are blocked by points within ``obstacle_sector_range_m`` of the robot's centre."""
        check_camera(camera)
        s = self.vision
        nz = self.noise
        h = camera.height_m
        rho, zlo, zhi, is_wall = self._planar_hits(scene, camera)  # (M, R), (M,), (M,), (M,)
        cosb = np.cos(self._ray_bearing)
        sinb = np.sin(self._ray_bearing)
        e_lo = -camera.tilt_rad - self._vhalf_down
        e_hi = -camera.tilt_rad + self._vhalf_up
        with np.errstate(invalid="ignore"):
            band_lo = h + rho * math.tan(e_lo)
            band_hi = h + rho * math.tan(e_hi)
            seen = np.isfinite(rho) & (zhi[:, None] >= band_lo) & (zlo[:, None] <= band_hi)
        rays = np.arange(rho.shape[1])
        if rho.shape[0]:
            k = np.argmin(np.where(seen, rho, np.inf), axis=0)
            first = np.where(seen[k, rays], rho[k, rays], np.inf)
            first_lo, first_hi, first_wall = zlo[k], zhi[k], is_wall[k] & np.isfinite(first)
            walls = np.where(is_wall[:, None], rho, np.inf)
            kw = np.argmin(walls, axis=0)
            wall_rho, wall_top = walls[kw, rays], zhi[kw]
        else:
            first = wall_rho = np.full(rays.size, np.inf)
            first_lo = first_hi = wall_top = np.zeros(rays.size)
            first_wall = np.zeros(rays.size, dtype=bool)
        depth = first * cosb  # optical z of the hit (untilted approximation)
        readable = np.isfinite(first) & (depth >= nz.min_range_m) & (depth <= nz.max_range_m)
        sigma = nz.obstacle_range_sigma_per_m2 * np.where(np.isfinite(first), first, 0.0) ** 2
        rho_meas = first + sigma * self._rng.standard_normal(rays.size)
        # the part of the surface the camera sees must include heights vision counts as obstacles
        with np.errstate(invalid="ignore"):
            vis_lo = np.maximum(first_lo, h + first * math.tan(e_lo))
            vis_hi = np.minimum(first_hi, h + first * math.tan(e_hi))
        counts = readable & (vis_hi >= s.obstacle_floor_margin_m) & (vis_lo <= s.obstacle_max_height_m)
        x = camera.forward_m + rho_meas * cosb
        y = rho_meas * sinb
        half_width = self.robot_radius_m + s.obstacle_margin_m
        in_corridor = counts & (np.abs(y) <= half_width) & (x > 0)
        nearest_m, nearest_bearing = math.inf, 0.0
        if in_corridor.any():
            i = int(np.argmin(np.where(in_corridor, x, np.inf)))
            nearest_m = float(x[i])
            nearest_bearing = math.atan2(float(y[i]), nearest_m)
        near = counts & (x * x + y * y <= s.obstacle_sector_range_m**2)
        blocked = np.bincount(self._sector_of_ray[near], minlength=s.obstacle_sectors) > 0
        corridor_rays = np.abs(self._ray_tan) <= half_width
        valid = self._valid_share(h, e_lo, e_hi, first, first_lo, first_hi, first_wall, readable, wall_rho, wall_top)
        valid = self._minus_target_box(valid, scene, camera, e_lo, e_hi)
        return ObstacleReport(
            stamp_s,
            nearest_m=nearest_m,
            nearest_bearing_rad=nearest_bearing,
            sector_bearings_rad=self.sector_bearings_rad,
            sectors_free=tuple(not bool(b) for b in blocked),
            sector_range_m=s.obstacle_sector_range_m,
            valid_fraction=float(valid[corridor_rays].mean()) if corridor_rays.any() else 0.0,
        )

    def perceive(self, scene: Scene, camera: CameraPose, stamp_s: float) -> Perception:
        """Target and obstacles together, as the daemon's perception step returns them."""
        self._seq += 1
        return Perception(self.observe(scene, camera, stamp_s), self.obstacles(scene, camera, stamp_s), self._seq)

    def _valid_share(
        self,
        h: float,
        e_lo: float,
        e_hi: float,
        first: F64,
        first_lo: F64,
        first_hi: F64,
        first_wall: npt.NDArray[np.bool_],
        readable: npt.NDArray[np.bool_],
        wall_rho: F64,
        wall_top: F64,
    ) -> F64:
        """Per ray, the share of the vertical field of view with a depth reading: floor nearer than
        the first surface, the first surface itself, and the wall behind it up to its top."""
        nz = self.noise
        span = e_hi - e_lo
        with np.errstate(invalid="ignore", divide="ignore"):
            e_bot = np.where(np.isfinite(first), np.arctan2(first_lo - h, first), 0.0)
            e_top = np.where(np.isfinite(first), np.arctan2(first_hi - h, first), 0.0)
            floor_near = -math.atan2(h, nz.min_range_m)
            floor_far = -math.atan2(h, nz.max_range_m)
            floor = _overlap(e_lo, np.minimum(np.minimum(e_bot, floor_far), e_hi), floor_near, np.inf)
            body = np.where(readable, _overlap(np.maximum(e_bot, e_lo), np.minimum(e_top, e_hi), -np.inf, np.inf), 0.0)
            behind_ok = ~first_wall & np.isfinite(wall_rho) & (wall_rho <= nz.max_range_m)
            e_wall_top = np.where(np.isfinite(wall_rho), np.arctan2(wall_top - h, wall_rho), 0.0)
            behind = np.where(behind_ok, _overlap(np.maximum(e_top, e_lo), np.minimum(e_wall_top, e_hi), -np.inf, np.inf), 0.0)
        share: F64 = np.clip((floor + body + behind) / span, 0.0, 1.0)
        return share

    def _minus_target_box(self, valid: F64, scene: Scene, camera: CameraPose, e_lo: float, e_hi: float) -> F64:
        """Vision cuts the target's box (grown by 25 % a side) out of the depth before counting
        readings; remove the same rows from the rays through it."""
        target = next((sp for sp in scene.spheres if sp.is_target), None)
        proj = None if target is None else project_world_sphere(self.intrinsics, camera, target)
        if proj is None or not math.isfinite(proj.u_px):
            return valid
        intr = self.intrinsics
        half = 1.5 * proj.radius_px
        cols = intr.cx_px - self._ray_tan * intr.fx_px
        inside = np.abs(cols - proj.u_px) <= half
        if not inside.any():
            return valid
        # elevation (up positive) of the box's top and bottom rows
        e_top = -math.atan((proj.v_px - half - intr.cy_px) / intr.fy_px) - camera.tilt_rad
        e_bot = -math.atan((proj.v_px + half - intr.cy_px) / intr.fy_px) - camera.tilt_rad
        cut = max(0.0, min(e_top, e_hi) - max(e_bot, e_lo)) / (e_hi - e_lo)
        out: F64 = np.where(inside, np.maximum(0.0, valid - cut), valid)
        return out

    def _planar_hits(self, scene: Scene, camera: CameraPose) -> tuple[F64, F64, F64, npt.NDArray[np.bool_]]:
        """Horizontal distance from the camera along every ray to every obstacle (M × R, inf =
        miss) and each obstacle's height span and whether it is a wall."""
        pose = camera.robot
        c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
        cam_x = pose.x_m + c * camera.forward_m
        cam_y = pose.y_m + s * camera.forward_m
        dx = c * np.cos(self._ray_bearing) - s * np.sin(self._ray_bearing)  # world-frame unit rays
        dy = s * np.cos(self._ray_bearing) + c * np.sin(self._ray_bearing)
        discs = [(cy.x_m, cy.y_m, cy.radius_m, 0.0, cy.height_m) for cy in scene.cylinders]
        discs += [(sp.x_m, sp.y_m, sp.radius_m, sp.z_m - sp.radius_m, sp.z_m + sp.radius_m) for sp in scene.spheres if not sp.is_target]
        # Only discs within reach matter: beyond the depth range nothing gives a reading, and a
        # disc behind the camera or outside the field of view is never hit by these rays.
        reach = self.noise.max_range_m / max(math.cos(self._ray_bearing[0]), 1e-3)
        keep = []
        for disc in discs:
            ox, oy = disc[0] - cam_x, disc[1] - cam_y
            fwd = c * ox + s * oy
            # inside the wedge, or within r of its edge: |lateral|·cos φ − fwd·sin φ ≤ r
            if fwd > -disc[2] and math.hypot(ox, oy) - disc[2] <= reach and abs(-s * ox + c * oy) - disc[2] * self._edge_sec <= max(fwd, 0.0) * self._max_tan + 1e-9:
                keep.append(disc)
        discs = keep
        rows: list[F64] = []
        spans: list[tuple[float, float, bool]] = []
        if discs:
            d = np.asarray(discs)
            rows.append(_rays_discs(cam_x, cam_y, dx, dy, d[:, 0], d[:, 1], d[:, 2]))
            spans += [(lo, hi, False) for lo, hi in d[:, 3:5].tolist()]
        for box in scene.boxes:
            rows.append(_ray_box(cam_x, cam_y, dx, dy, box.x_m, box.y_m, box.size_x_m, box.size_y_m, box.yaw_rad)[None, :])
            spans.append((0.0, box.height_m, False))
        if scene.room is not None:
            r = scene.room
            rows.append(_ray_room(cam_x, cam_y, dx, dy, r.min_x_m, r.min_y_m, r.max_x_m, r.max_y_m)[None, :])
            spans.append((0.0, r.height_m, True))
        if scene.chamber is not None:
            ch = scene.chamber
            rows.append(_ray_chamber(cam_x, cam_y, dx, dy, ch.x_m, ch.y_m, ch.radius_m)[None, :])
            spans.append((0.0, ch.height_m, True))
        if not rows:
            return np.zeros((0, dx.size)), np.zeros(0), np.zeros(0), np.zeros(0, dtype=bool)
        sp = np.asarray(spans, dtype=np.float64).reshape(-1, 3)
        return np.vstack(rows), sp[:, 0], sp[:, 1], sp[:, 2] > 0

def _clearly_outside_image(intr: CameraIntrinsics, proj: SphereProjection | None) -> bool:
    """The ball's whole image (an ellipse within ``semi_major_px`` of its centre, plus a pixel)
    misses the image: none of ``sphere_visibility``'s samples (all inside the silhouette) can
    fall on a pixel, so its in-image share would be 0 — decided without sampling."""
    if proj is None:
        return False
    reach = proj.semi_major_px + 1.0
    return (
        proj.u_px + reach < -0.5
        or proj.u_px - reach > intr.width_px - 0.5
        or proj.v_px + reach < -0.5
        or proj.v_px - reach > intr.height_px - 0.5
    )


def _near_sight_line(scene: Scene, camera: CameraPose, target: Sphere) -> Scene:
    """``scene`` without the robots (cylinders) that cannot come near the camera → ball sight
    line: a footprint grown by the ball's radius that misses the line's bounding box misses
    the line.  A cheap superset of what ``sphere_visibility`` keeps as possible occluders (it
    still makes the exact test on the rest), so many-robot scenes cost what the few near the
    line cost; the result is the same."""
    if len(scene.cylinders) < 4:
        return scene
    pose = camera.robot
    cx = pose.x_m + math.cos(pose.theta_rad) * camera.forward_m
    cy = pose.y_m + math.sin(pose.theta_rad) * camera.forward_m
    grow = target.radius_m + _BOX_SLACK_M
    x0, x1 = min(cx, target.x_m) - grow, max(cx, target.x_m) + grow
    y0, y1 = min(cy, target.y_m) - grow, max(cy, target.y_m) + grow
    near = tuple(
        c for c in scene.cylinders
        if c.x_m + c.radius_m > x0 and c.x_m - c.radius_m < x1 and c.y_m + c.radius_m > y0 and c.y_m - c.radius_m < y1
    )
    if len(near) == len(scene.cylinders):
        return scene
    return Scene(scene.spheres, near, scene.boxes, scene.room, scene.chamber, scene.floor_color, scene.lighting, scene.stamp_s)


_BOX_SLACK_M = 1e-3
"""Bounding-box slack of the sight-line pre-filter (far above rounding; only costs exactness tests)."""


def _overlap(lo: float | F64, hi: float | F64, a: float, b: float) -> F64:
    """Length of [lo, hi] ∩ [a, b] (0 when empty)."""
    out: F64 = np.maximum(0.0, np.minimum(hi, b) - np.maximum(lo, a))
    return out


def _rays_discs(ox: float, oy: float, dx: F64, dy: F64, cx: F64, cy: F64, r: F64) -> F64:
    """Distance along unit rays (R,) to the near side of discs (M,) seen from outside: (M, R)."""
    px, py = (ox - cx)[:, None], (oy - cy)[:, None]
    b = px * dx[None, :] + py * dy[None, :]
    c = px * px + py * py - (r * r)[:, None]
    disc = b * b - c
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    out: F64 = np.where((disc >= 0) & (t > 0) & (c > 0), t, np.inf)
    return out


def _ray_chamber(ox: float, oy: float, dx: F64, dy: F64, cx: float, cy: float, r: float) -> F64:
    """Distance along unit rays to a circular wall: from inside the far crossing, from outside the near one."""
    px, py = ox - cx, oy - cy
    b = px * dx + py * dy
    c = px * px + py * py - r * r
    disc = b * b - c
    sq = np.sqrt(np.maximum(disc, 0.0))
    if c <= 0:
        inside: F64 = -b + sq
        return inside
    t = -b - sq
    out: F64 = np.where((disc >= 0) & (t > 0), t, np.inf)
    return out


def _ray_box(ox: float, oy: float, dx: F64, dy: F64, bx: float, by: float, sx: float, sy: float, yaw: float) -> F64:
    """Distance along unit rays to the outside of a yawed rectangle (inf = miss)."""
    c, s = math.cos(yaw), math.sin(yaw)
    px, py = ox - bx, oy - by
    lx, ly = c * px + s * py, -s * px + c * py
    rx, ry = c * dx + s * dy, -s * dx + c * dy
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (-sx / 2 - lx) / rx, (sx / 2 - lx) / rx
        t3, t4 = (-sy / 2 - ly) / ry, (sy / 2 - ly) / ry
        near = np.maximum(np.minimum(t1, t2), np.minimum(t3, t4))
        far = np.minimum(np.maximum(t1, t2), np.maximum(t3, t4))
    ok = (near <= far) & (near > 0)
    return np.where(ok, near, np.inf)


def _ray_room(ox: float, oy: float, dx: F64, dy: F64, x0: float, y0: float, x1: float, y1: float) -> F64:
    """Distance along unit rays from inside a rectangle to its walls."""
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(dx > 0, (x1 - ox) / dx, np.where(dx < 0, (x0 - ox) / dx, np.inf))
        ty = np.where(dy > 0, (y1 - oy) / dy, np.where(dy < 0, (y0 - oy) / dy, np.inf))
    t: F64 = np.minimum(tx, ty)
    return np.where(t > 0, t, np.inf)


__all__ = ["GeometricSensor", "SensorNoise"]
