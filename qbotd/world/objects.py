"""The synthetic Kinect's objects: spheres (the ball, robots' shells), cylinders and boxes.

Each is ray-cast only inside its projected bounding box and z-tested against the depth buffer;
:func:`draw_objects` returns the boxes drawn, where silhouettes (hence Kinect artefacts) can be.
``labels`` (optional) receives LABEL_SPHERE/CYLINDER/BOX + the object's index where it shows.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from qbotd.core.camera import CameraIntrinsics
from qbotd.world.projection import project_sphere
from qbotd.world.raycast import (
    F32,
    F64,
    LABEL_BOX,
    LABEL_CYLINDER,
    LABEL_SPHERE,
    U8,
    U16,
    CameraFrame,
    Rays,
    palette,
)
from qbotd.world.scene import Box, Cylinder, Lighting, Rgb, Scene, Sphere


def _bbox(intr: CameraIntrinsics, rays: Rays, frame: CameraFrame, corners: list[tuple[float, float, float]]) -> tuple[int, int, int, int] | None:
    """Pixel rectangle (r0, r1, c0, c1) covering world points ``corners``; None if behind."""
    c, s = math.cos(rays.tilt_rad), math.sin(rays.tilt_rad)
    us: list[float] = []
    vs: list[float] = []
    behind = 0
    if not all(math.isfinite(v) for corner in corners for v in corner):
        return None  # an object with a NaN/inf coordinate cannot be drawn
    for wx, wy, wz in corners:
        f, lft = frame.to_level(wx, wy)
        up = wz - rays.height_m
        z_opt = c * f - s * up
        if z_opt <= 1e-3:
            behind += 1
            continue
        us.append(intr.fx_px * -lft / z_opt + intr.cx_px)
        vs.append(intr.fy_px * (-s * f - c * up) / z_opt + intr.cy_px)
    if behind == len(corners):
        return None
    if behind:
        # straddles the camera plane: the projection is unbounded; cast over the whole image
        return 0, rays.h, 0, rays.w
    r0 = max(0, int(math.floor(min(vs))) - 1)
    r1 = min(rays.h, int(math.ceil(max(vs))) + 2)
    c0 = max(0, int(math.floor(min(us))) - 1)
    c1 = min(rays.w, int(math.ceil(max(us))) + 2)
    if r0 >= r1 or c0 >= c1:
        return None
    return r0, r1, c0, c1

def _sphere_bbox(intr: CameraIntrinsics, rays: Rays, frame: CameraFrame, sph: Sphere) -> tuple[int, int, int, int] | None:
    """Pixel rectangle around the sphere's exact image ellipse (its bounding cube's if the
    sphere reaches behind the camera plane)."""
    f, lft = frame.to_level(sph.x_m, sph.y_m)
    up = sph.z_m - rays.height_m
    c, s = math.cos(rays.tilt_rad), math.sin(rays.tilt_rad)
    proj = project_sphere(intr, (-lft, -s * f - c * up, c * f - s * up), sph.radius_m)
    if proj is None or not math.isfinite(proj.u_px):
        r = sph.radius_m
        corners = [(sph.x_m + a * r, sph.y_m + b * r, sph.z_m + k * r) for a in (-1, 1) for b in (-1, 1) for k in (-1, 1)]
        return _bbox(intr, rays, frame, corners)
    ca, sa = math.cos(proj.angle_rad), math.sin(proj.angle_rad)
    a, b = proj.semi_major_px, proj.semi_minor_px
    hw = math.sqrt((a * ca) ** 2 + (b * sa) ** 2) + 1.0
    hh = math.sqrt((a * sa) ** 2 + (b * ca) ** 2) + 1.0
    r0, r1 = max(0, int(math.floor(proj.v_px - hh))), min(rays.h, int(math.ceil(proj.v_px + hh)) + 1)
    c0, c1 = max(0, int(math.floor(proj.u_px - hw))), min(rays.w, int(math.ceil(proj.u_px + hw)) + 1)
    if r0 >= r1 or c0 >= c1:
        return None
    return r0, r1, c0, c1

def draw_objects(
    intr: CameraIntrinsics, scene: Scene, rays: Rays, frame: CameraFrame, z: F32, rgb: U8 | None, labels: U16 | None
) -> list[tuple[int, int, int, int]]:
    """Ray-cast every object inside its bounding box, z-tested against ``z``.  Returns the
    boxes of the objects drawn (where silhouettes, hence Kinect artefacts, can be)."""
    drawn: list[tuple[int, int, int, int]] = []
    grow = drawn.append

    for i, sph in enumerate(scene.spheres):
        box = _sphere_bbox(intr, rays, frame, sph)
        if box is not None and _sphere(scene, rays, frame, sph, box, z, rgb, labels, LABEL_SPHERE + i):
            grow(box)
    for i, cyl in enumerate(scene.cylinders):
        r = cyl.radius_m
        corners = [(cyl.x_m + a * r, cyl.y_m + b * r, hgt) for a in (-1, 1) for b in (-1, 1) for hgt in (0.0, cyl.height_m)]
        box = _bbox(intr, rays, frame, corners)
        if box is not None and _cylinder(scene, rays, frame, cyl, box, z, rgb, labels, LABEL_CYLINDER + i):
            grow(box)
    for i, bx in enumerate(scene.boxes):
        cy, sy = math.cos(bx.yaw_rad), math.sin(bx.yaw_rad)
        corners = []
        for a in (-0.5, 0.5):
            for b in (-0.5, 0.5):
                px, py = a * bx.size_x_m, b * bx.size_y_m
                for hgt in (0.0, bx.height_m):
                    corners.append((bx.x_m + cy * px - sy * py, bx.y_m + sy * px + cy * py, hgt))
        box = _bbox(intr, rays, frame, corners)
        if box is not None and _box(scene, rays, frame, bx, box, z, rgb, labels, LABEL_BOX + i):
            grow(box)
    return drawn

def _commit(
    box: tuple[int, int, int, int],
    t: F32 | F64,
    lambert: F32 | F64,
    color: Rgb,
    lighting: Lighting,
    z: F32,
    rgb: U8 | None,
    labels: U16 | None,
    label: int,
) -> bool:
    """Z-test the block's hits against the depth buffer and write the winners."""
    r0, r1, c0, c1 = box
    zb = z[r0:r1, c0:c1]
    t32 = t.astype(np.float32)
    win = t32 < zb
    if not win.any():
        return False
    w8 = win.view(np.uint8)
    cv2.copyTo(t32, w8, zb)
    if rgb is not None:
        with np.errstate(invalid="ignore"):
            idx = np.clip(lambert * np.float32(255.0) + np.float32(0.5), 0.0, 255.0).astype(np.uint8)
        if idx.shape != t.shape:
            idx = np.ascontiguousarray(np.broadcast_to(idx, t.shape))
        shaded = cv2.LUT(cv2.merge((idx, idx, idx)), palette(color, lighting))
        cv2.copyTo(shaded, w8, rgb[r0:r1, c0:c1])
    if labels is not None:
        labels[r0:r1, c0:c1][win] = label
    return True

def _block(rays: Rays, box: tuple[int, int, int, int]) -> tuple[F64, F64, F64]:
    r0, r1, c0, c1 = box
    return rays.fwd_rows(r0, r1), rays.left[:, c0:c1], rays.up[r0:r1]

def _block32(rays: Rays, box: tuple[int, int, int, int]) -> tuple[F32, F32, F32]:
    r0, r1, c0, c1 = box
    f = rays.fwd32 if rays.fwd32.shape[0] == 1 else rays.fwd32[r0:r1]
    return f, rays.left32[:, c0:c1], rays.up32[r0:r1]

def _sphere(
    scene: Scene, rays: Rays, frame: CameraFrame, sph: Sphere, box: tuple[int, int, int, int], z: F32, rgb: U8 | None,
    labels: U16 | None, label: int,
) -> bool:
    f, lft, up = _block32(rays, box)
    sf, sl = frame.to_level(sph.x_m, sph.y_m)
    su = sph.z_m - rays.height_m
    r0, r1, c0, c1 = box
    # |t·d − S|² = r²  →  a t² − 2 b t + c = 0, near root t = c / (b + √(b² − a c)) (stable)
    a = rays.len2_row32[r0:r1] + rays.len2_col32[:, c0:c1]
    b = (f * np.float32(sf) + up * np.float32(su)) + lft * np.float32(sl)
    c = np.float32(sf * sf + sl * sl + su * su - sph.radius_m**2)
    if c <= 0:
        return False  # camera inside the ball
    disc = b * b
    disc -= a * c
    miss = disc < 0
    np.maximum(disc, 0, out=disc)
    np.sqrt(disc, out=disc)
    disc += b
    with np.errstate(divide="ignore"):
        t = c / disc
    t[miss | (b <= 0)] = np.inf
    # Lambert: n·L = (t·(d·L) − S·L) / r
    lf, ll, lu = frame.light
    d_dot_l = (f * np.float32(lf) + up * np.float32(lu)) + lft * np.float32(ll)
    with np.errstate(invalid="ignore"):
        lam = (t * d_dot_l - np.float32(sf * lf + sl * ll + su * lu)) * np.float32(1.0 / sph.radius_m)
    return _commit(box, t, lam, sph.color, scene.lighting, z, rgb, labels, label)

def _cylinder(
    scene: Scene, rays: Rays, frame: CameraFrame, cyl: Cylinder, box: tuple[int, int, int, int], z: F32, rgb: U8 | None,
    labels: U16 | None, label: int,
) -> bool:
    f, lft, up = _block32(rays, box)
    pf, pl = frame.to_level(cyl.x_m, cyl.y_m)
    h = rays.height_m
    top = cyl.height_m - h
    r = cyl.radius_m
    # Side: only the horizontal direction matters — one value per column when untilted.
    a = f * f + lft * lft
    b = f * np.float32(pf) + lft * np.float32(pl)
    c = np.float32(pf * pf + pl * pl - r * r)
    if c <= 0:
        return False  # camera inside (its own body)
    disc = b * b - a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        t_side = c / (b + np.sqrt(np.maximum(disc, 0)))
    t_side[(disc < 0) | (b <= 0)] = np.inf
    lf, ll, lu = frame.light
    with np.errstate(invalid="ignore"):
        lam_side = ((t_side * f - np.float32(pf)) * np.float32(lf) + (t_side * lft - np.float32(pl)) * np.float32(ll)) * np.float32(1.0 / r)
    zh = t_side * up  # hit height relative to the camera
    with np.errstate(invalid="ignore"):
        t = np.where((zh >= np.float32(-h)) & (zh <= np.float32(top)), t_side, np.float32(np.inf))
    lam = np.broadcast_to(lam_side, t.shape)
    if top < 0:
        # camera above the top: the top cap z = height is visible, at t = top / up (rows looking down)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_top = np.where(up < 0, np.float32(top) / up, np.float32(np.inf))
            tf = t_top * f - np.float32(pf)
            tl = t_top * lft - np.float32(pl)
            on_top = (tf * tf + tl * tl <= np.float32(r * r)) & (t_top < t)
        t = np.where(on_top, t_top, t)
        lam = np.where(on_top, np.float32(max(0.0, lu)), lam)
    return _commit(box, t, lam, cyl.color, scene.lighting, z, rgb, labels, label)

def _box(
    scene: Scene, rays: Rays, frame: CameraFrame, bx: Box, box: tuple[int, int, int, int], z: F32, rgb: U8 | None,
    labels: U16 | None, label: int,
) -> bool:
    f, lft, up = _block(rays, box)
    pf, pl = frame.to_level(bx.x_m, bx.y_m)
    # box yaw relative to the camera heading
    psi = bx.yaw_rad - math.atan2(frame.sin_t, frame.cos_t)
    cp, sp = math.cos(psi), math.sin(psi)
    # rays and origin in the box frame (origin = camera)
    rx = cp * f + sp * lft
    ry = -sp * f + cp * lft
    ox, oy = -(cp * pf + sp * pl), -(-sp * pf + cp * pl)
    oz = rays.height_m
    hx, hy = bx.size_x_m / 2, bx.size_y_m / 2
    with np.errstate(invalid="ignore", divide="ignore"):
        tx1, tx2 = (-hx - ox) / rx, (hx - ox) / rx
        ty1, ty2 = (-hy - oy) / ry, (hy - oy) / ry
        tz1, tz2 = (0.0 - oz) / up, (bx.height_m - oz) / up
        nx, ny, nz = np.minimum(tx1, tx2), np.minimum(ty1, ty2), np.minimum(tz1, tz2)
        fx, fy, fz = np.maximum(tx1, tx2), np.maximum(ty1, ty2), np.maximum(tz1, tz2)
        # rays parallel to a slab: inside it → (−inf, inf), outside → empty
        nx, fx = _parallel(rx, ox, hx, -hx, nx, fx)
        ny, fy = _parallel(ry, oy, hy, -hy, ny, fy)
        nz, fz = _parallel(up, oz, bx.height_m, 0.0, nz, fz)
        t_near = np.maximum(np.maximum(nx, ny), nz)
        t_far = np.minimum(np.minimum(fx, fy), fz)
        hit = (t_near <= t_far) & (t_near > 1e-6)
        t = np.where(hit, t_near, np.inf)
    lf, ll, lu = frame.light
    # light in the box frame
    blx, bly = cp * lf + sp * ll, -sp * lf + cp * ll
    lam_x = np.maximum(0.0, -np.sign(rx) * blx)
    lam_y = np.maximum(0.0, -np.sign(ry) * bly)
    lam_z = np.maximum(0.0, -np.sign(up) * lu)
    lam = np.where(t_near == nx, lam_x, np.where(t_near == ny, lam_y, lam_z))
    lam = np.broadcast_to(lam, t.shape)
    return _commit(box, t, lam, bx.color, scene.lighting, z, rgb, labels, label)


def _parallel(r: F64, o: float, hi: float, lo: float, n: F64, f: F64) -> tuple[F64, F64]:
    """Fix the slab interval of rays parallel to it (division by zero gave nan/±inf)."""
    par = np.abs(r) < 1e-12
    if not par.any():
        return n, f
    inside = lo <= o <= hi
    n = np.where(par, -np.inf if inside else np.inf, n)
    f = np.where(par, np.inf if inside else -np.inf, f)
    return n, f
