"""The synthetic Kinect's surfaces: the floor's tiles and the room's and chamber's walls.

The floor (z = 0) seen from a camera at fixed height and tilt is the same whatever the robot's
planar pose (its depth and colour are cached by :class:`~qbotd.world.render.Renderer`); vertical
walls depend only on the ray's horizontal direction: with no tilt that is one value per column,
computed on a 1×W row and broadcast.  ``labels`` (optional) receives LABEL_WALL where a wall shows.
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from qbotd.world.raycast import (
    F32,
    F64,
    LABEL_WALL,
    U8,
    U16,
    BoolA,
    CameraFrame,
    Rays,
    constant_image,
    constant_rgb,
    floor_shade,
    palette,
    shade_factor,
)
from qbotd.world.scene import Scene

_NO_WALL = 5


def _wall_tops(scene: Scene) -> F64:
    """Wall-top height by wall id (room faces 0–3, chamber 4, none 5 → +inf: never over)."""
    room_h = scene.room.height_m if scene.room is not None else 0.0
    ch_h = scene.chamber.height_m if scene.chamber is not None else 0.0
    return np.array([room_h] * 4 + [ch_h, np.inf])


def _wall_colours(scene: Scene, wid: npt.NDArray[np.intp], lam: F64) -> U8:
    """Shaded wall colour per ray (same leading shape as ``wid``, plus 3)."""
    albedo = np.zeros((6, 3))
    if scene.room is not None:
        albedo[:4] = scene.room.color
    if scene.chamber is not None:
        albedo[4] = scene.chamber.color
    factor = np.asarray(shade_factor(scene.lighting, lam))
    out: U8 = np.ascontiguousarray(np.clip(albedo[wid] * factor[..., None] + 0.5, 0.0, 255.0).astype(np.uint8))
    return out


def _inside_room(scene: Scene, frame: CameraFrame) -> bool:
    """Whether the camera is inside the room (or there is no room)."""
    r = scene.room
    return r is None or (r.min_x_m < frame.x_m < r.max_x_m and r.min_y_m < frame.y_m < r.max_y_m)



def floor_tiles(scene: Scene, rays: Rays, frame: CameraFrame, rgb: U8, tile_m: float) -> None:
    """Darken every other floor tile by 8 % (world-fixed checkerboard of ``floor_tile_m``)."""
    rows = np.nonzero(rays.floor_rows)[0]
    if rows.size == 0:
        return
    r0 = int(rows[0])
    t = rays.floor_t[r0:].astype(np.float64)  # (rows, 1) ray parameter at the floor
    f = rays.fwd if rays.fwd.shape[0] == 1 else rays.fwd[r0:]
    inv = 1.0 / tile_m
    # Floor point of each pixel in tile units = (camera + t·(dx, dy)) / tile, with (dx, dy) the
    # ray's world direction: per row an offset plus a multiple of left[col].  The offsets are
    # reduced modulo 2 tiles (parity is all that matters) so float32 keeps its precision.
    ax = np.mod((frame.x_m + t * frame.cos_t * f) * inv, 2.0).astype(np.float32)
    ay = np.mod((frame.y_m + t * frame.sin_t * f) * inv, 2.0).astype(np.float32)
    gx = ax + (t * (-frame.sin_t * inv)).astype(np.float32) * rays.left32
    gy = ay + (t * (frame.cos_t * inv)).astype(np.float32) * rays.left32
    np.floor(gx, out=gx)
    np.floor(gy, out=gy)
    gx += gy
    odd = (gx.astype(np.int32) & 1).astype(np.uint8)
    floor = constant_rgb(scene.floor_color, 0.92 * floor_shade(scene.lighting))
    cv2.copyTo(constant_image((rgb.shape[0] - r0, rgb.shape[1], 3), floor), odd, rgb[r0:])

def background_depth(scene: Scene, rays: Rays, frame: CameraFrame, rgb: U8 | None, labels: U16 | None) -> F32:
    """Depth (float32 m, inf = nothing) of floor and walls; paints the walls into ``rgb``."""
    z = rays.floor_t_full.copy()
    if scene.room is None and scene.chamber is None:
        return z
    if scene.room is not None and scene.chamber is not None:
        # Both: draw each wall system z-tested, so a ray over the nearer one's top can still
        # meet the farther one.
        _walls_into(Scene(room=scene.room, lighting=scene.lighting), rays, frame, z, rgb, labels)
        return _walls_into(Scene(chamber=scene.chamber, lighting=scene.lighting), rays, frame, z, rgb, labels, ztest=True)
    return _walls_into(scene, rays, frame, z, rgb, labels)

def _walls_into(
    scene: Scene, rays: Rays, frame: CameraFrame, z: F32, rgb: U8 | None, labels: U16 | None, ztest: bool = False
) -> F32:
    """Draw the scene's walls into ``z`` (and ``rgb``) where they are nearer.  Without
    ``ztest`` the untilted fast path assumes ``z`` holds only the floor."""
    if rays.fwd.shape[0] != 1 and _inside_room(scene, frame):
        return _tilted_walls(scene, rays, frame, z, rgb, labels)
    hits = _wall_hits(scene, rays, frame)
    if hits is None:
        return z
    t, wid, lam = hits
    top_minus_h = _wall_tops(scene)[wid] - rays.height_m
    colour = _wall_colours(scene, wid, lam)
    if t.shape[0] == 1:
        # Untilted camera: one hit per column.  The wall shows on rows [v_top, v_bot): below the
        # row where the ray passes over the wall's top (t·up ≤ top − h) and above the row where
        # the floor is nearer (t·(−up) < h).  −up increases down the image, so both are
        # searchsorted row indices.
        tt = t[0]
        neg_up = rays.neg_up
        with np.errstate(divide="ignore", invalid="ignore"):
            v_top = np.searchsorted(neg_up, -top_minus_h[0] / tt, side="left")
            v_bot = np.searchsorted(neg_up, rays.height_m / tt, side="left")
        v_top[~np.isfinite(tt)] = rays.h
        mask = cv2.bitwise_and(
            cv2.compare(rays.rows_full, cv2.repeat(v_top.astype(np.uint16)[None, :], rays.h, 1), cv2.CMP_GE),
            cv2.compare(rays.rows_full, cv2.repeat(v_bot.astype(np.uint16)[None, :], rays.h, 1), cv2.CMP_LT),
        )
        t_img = cv2.repeat(tt.astype(np.float32)[None, :], rays.h, 1)
        if ztest:
            mask = cv2.bitwise_and(mask, cv2.compare(t_img, z, cv2.CMP_LT))
        cv2.copyTo(t_img, mask, z)
        if rgb is not None:
            cv2.copyTo(cv2.repeat(colour, rays.h, 1), mask, rgb)
        shown = mask > 0
    else:
        with np.errstate(invalid="ignore"):
            shown = ~(t * rays.up > top_minus_h) & (t < z)
        np.copyto(z, t.astype(np.float32), where=shown)
        if rgb is not None:
            cv2.copyTo(colour, shown.view(np.uint8), rgb)
    if labels is not None:
        labels[shown] = LABEL_WALL
    return z

def _tilted_walls(scene: Scene, rays: Rays, frame: CameraFrame, z: F32, rgb: U8 | None, labels: U16 | None) -> F32:
    """Walls for a tilted camera inside the room (rays differ per row and column).

    A vertical plane with outward normal n at distance d is hit at t = d / (n·ray); n·ray is
    α·fwd[row] + β·left[col], an outer sum, so from inside the room the wall seen is the one
    with the largest n·ray/d.  The chamber is a per-pixel quadratic."""
    c, s = frame.cos_t, frame.sin_t
    f, lft = rays.fwd32, rays.left32
    lx, ly, _ = frame.light
    wlx, wly = c * lx - s * ly, s * lx + c * ly
    t: F32 | None = None
    faces: list[tuple[F32, tuple[int, int, int]]] = []
    if scene.room is not None:
        room = scene.room
        planes = (
            (-1.0, 0.0, frame.x_m - room.min_x_m),
            (1.0, 0.0, room.max_x_m - frame.x_m),
            (0.0, -1.0, frame.y_m - room.min_y_m),
            (0.0, 1.0, room.max_y_m - frame.y_m),
        )
        for nx, ny, d in planes:
            d = max(d, 1e-6)
            v = f * np.float32((nx * c + ny * s) / d) + lft * np.float32((-nx * s + ny * c) / d)
            lam = max(0.0, -(nx * wlx + ny * wly))  # the inner face's normal is −n
            faces.append((v, constant_rgb(room.color, float(shade_factor(scene.lighting, lam)))))
        invz = np.maximum(np.maximum(faces[0][0], faces[1][0]), np.maximum(faces[2][0], faces[3][0]))
        with np.errstate(divide="ignore"):
            t = np.divide(np.float32(1.0), invz)
        room_invz = invz
        top_minus_h0 = room.height_m - rays.height_m
        if scene.chamber is None and top_minus_h0 > 0:
            # Camera below the top, z = floor only: "below the top" (t·up ≤ T ⇔ invz ≥ up/T)
            # and "before the floor" (invz > 1/t_floor) are both per-row thresholds on invz.
            with np.errstate(divide="ignore"):
                thr = np.maximum(rays.up32 / np.float32(top_minus_h0), np.float32(1.0) / rays.floor_t)
            shown_room = invz > thr
            m8r = shown_room.view(np.uint8)
            cv2.copyTo(t, m8r, z)
            if rgb is not None:
                walls_rgb = constant_image(rgb.shape, faces[0][1]).copy()
                for v, colour in faces[1:]:
                    cv2.copyTo(constant_image(rgb.shape, colour), cv2.compare(v, invz, cv2.CMP_EQ), walls_rgb)
                cv2.copyTo(walls_rgb, m8r, rgb)
            if labels is not None:
                labels[shown_room] = LABEL_WALL
            return z
    chamber_near: BoolA | None = None
    chamber_rgb: U8 | None = None
    if scene.chamber is not None:
        ch = scene.chamber
        ox, oy = frame.x_m - ch.x_m, frame.y_m - ch.y_m
        of, ol = c * ox + s * oy, -s * ox + c * oy  # level-frame offset from the chamber's centre
        a = f * f + lft * lft
        b = f * np.float32(of) + lft * np.float32(ol)
        cc = np.float32(of * of + ol * ol - ch.radius_m**2)
        disc = b * b - a * cc
        with np.errstate(invalid="ignore", divide="ignore"):
            sq = np.sqrt(np.maximum(disc, 0))
            if cc < 0:
                tc = (sq - b) / a  # from inside: the far crossing
            else:
                tc = np.where((disc >= 0) & (b < 0), cc / (sq - b), np.float32(np.inf))
            hf, hl = tc * f + np.float32(of), tc * lft + np.float32(ol)  # hit point from the centre
            flip = np.where(hf * f + hl * lft > 0, np.float32(-1.0 / ch.radius_m), np.float32(1.0 / ch.radius_m))
            lam_c = np.clip((hf * np.float32(lx) + hl * np.float32(ly)) * flip, 0.0, 1.0)
        tc32: F32 = tc.astype(np.float32)
        if rgb is not None:
            idx = (lam_c * np.float32(255.0) + np.float32(0.5)).astype(np.uint8)
            chamber_rgb = np.asarray(cv2.LUT(cv2.merge((idx, idx, idx)), palette(ch.color, scene.lighting)), dtype=np.uint8)
        if t is None:
            t, chamber_near = tc32, np.ones(tc32.shape, dtype=bool)
        else:
            chamber_near = tc32 < t
            np.minimum(t, tc32, out=t)
    assert t is not None
    if scene.room is not None and scene.chamber is not None and chamber_near is not None:
        top_minus_h: float | F32 = np.where(chamber_near, np.float32(scene.chamber.height_m), np.float32(scene.room.height_m)) - np.float32(rays.height_m)
    else:
        top_minus_h = (scene.room.height_m if scene.room is not None else scene.chamber.height_m if scene.chamber is not None else 0.0) - rays.height_m
    with np.errstate(invalid="ignore"):
        shown = (t * rays.up32 <= top_minus_h) & (t < z)
    m8 = shown.view(np.uint8)
    cv2.copyTo(t, m8, z)
    if rgb is not None:
        for v, colour in faces:
            face = cv2.bitwise_and(cv2.compare(v, room_invz, cv2.CMP_EQ), m8)
            cv2.copyTo(constant_image(rgb.shape, colour), face, rgb)
        if chamber_rgb is not None and chamber_near is not None:
            cv2.copyTo(chamber_rgb, (shown & chamber_near).view(np.uint8), rgb)
    if labels is not None:
        labels[shown] = LABEL_WALL
    return z

def _wall_hits(scene: Scene, rays: Rays, frame: CameraFrame) -> tuple[F64, npt.NDArray[np.intp], F64] | None:
    """First hit of every ray with the room walls or the chamber wall, ignoring wall tops.

    Only the horizontal ray direction matters, so the arrays are 1×W for an untilted camera
    and H×W otherwise.  Returns (t, wall id, lambert): t = inf where nothing is hit; wall ids
    0–3 are the room's x-min, x-max, y-min, y-max faces, 4 the chamber, 5 none."""
    if scene.room is None and scene.chamber is None:
        return None
    fwd, left = rays.fwd, rays.left
    dx = frame.cos_t * fwd - frame.sin_t * left
    dy = frame.sin_t * fwd + frame.cos_t * left
    shape = np.broadcast_shapes(dx.shape, (1, rays.w))
    best_t = np.full(shape, np.inf)
    wid = np.full(shape, _NO_WALL, dtype=np.intp)
    lam = np.zeros(shape)
    lx, ly, _ = frame.light
    wlx = frame.cos_t * lx - frame.sin_t * ly  # towards-the-light, world frame
    wly = frame.sin_t * lx + frame.cos_t * ly
    with np.errstate(divide="ignore", invalid="ignore"):
        if scene.room is not None:
            room = scene.room
            faces = (
                (room.min_x_m, dx, frame.x_m, dy, frame.y_m, room.min_y_m, room.max_y_m),
                (room.max_x_m, dx, frame.x_m, dy, frame.y_m, room.min_y_m, room.max_y_m),
                (room.min_y_m, dy, frame.y_m, dx, frame.x_m, room.min_x_m, room.max_x_m),
                (room.max_y_m, dy, frame.y_m, dx, frame.x_m, room.min_x_m, room.max_x_m),
            )
            for k, (value, d, o, d_other, o_other, lo, hi) in enumerate(faces):
                t = (value - o) / d
                other = o_other + t * d_other
                ok = (t > 1e-9) & (other >= lo - 1e-9) & (other <= hi + 1e-9) & (t < best_t)
                best_t = np.where(ok, t, best_t)
                wid = np.where(ok, k, wid)
            # The face seen is the one whose normal points back along the ray.
            wall_normals = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
            inward = wall_normals @ np.array([wlx, wly])
            lam = np.where(wid < 4, np.maximum(0.0, np.append(inward, 0.0)[np.minimum(wid, 4)]), lam)
        if scene.chamber is not None:
            ch = scene.chamber
            ox, oy = frame.x_m - ch.x_m, frame.y_m - ch.y_m
            a = dx * dx + dy * dy
            b = ox * dx + oy * dy
            c = ox * ox + oy * oy - ch.radius_m**2
            disc = b * b - a * c
            sq = np.sqrt(np.maximum(disc, 0.0))
            t_near, t_far = (-b - sq) / a, (-b + sq) / a
            t = np.where(t_near > 1e-9, t_near, t_far)
            ok = (disc >= 0) & (t > 1e-9) & (t < best_t)
            nx, ny = (ox + t * dx) / ch.radius_m, (oy + t * dy) / ch.radius_m
            facing = np.where(nx * dx + ny * dy > 0, -1.0, 1.0)  # the normal that faces the ray
            best_t = np.where(ok, t, best_t)
            wid = np.where(ok, 4, wid)
            lam = np.where(ok, np.maximum(0.0, facing * (nx * wlx + ny * wly)), lam)
    return best_t, wid, lam
