"""Figures of a recorded run (matplotlib, Agg backend), like the seed's Figures 3–10.

:func:`load_run` turns a :class:`~qbotd.telemetry.reading.Recording` into arrays per robot;
:func:`plot_all` writes the PNGs and returns, per figure, its path and the data range each axes
shows (also written to ``figures.json`` beside them), so a test — or a person — can check a
figure against the recording without looking at pixels:

- ``paths.png``: every robot's path and the target's (``/world/target``, else the fused
  estimate), start ○ and end ■ markers, the chamber wall or room from ``/world/scene``;
- ``speeds.png``: linear (m/s) and angular (rad/s) speed vs time per robot, commanded
  (``wheel_cmd``) and measured (differentiated pose);
- ``modes.png``: mode timeline per robot;
- ``encirclement.png``: radius error (distance to the target − encirclement radius, m) and
  spacing error (angular gap to the next robot − 360°/N, degrees) vs time;
- ``detection.png``: fraction of frames with the target detected, per 1 s window.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from qbotd.telemetry import sink
from qbotd.telemetry.protowire import WireError, decode_pose_in_frame
from qbotd.telemetry.reading import Recording

Array = npt.NDArray[np.float64]


@dataclass
class RobotSeries:
    """One robot's time series (seconds on the run's clock)."""

    pose_t: Array
    x: Array
    y: Array
    theta: Array
    cmd_t: Array
    cmd_v: Array
    cmd_w: Array
    modes: list[tuple[float, str]]
    det_t: Array
    detected: npt.NDArray[np.bool_]
    est_t: Array
    est_x: Array
    est_y: Array


@dataclass
class RunData:
    robots: dict[str, RobotSeries]
    target_t: Array
    target_x: Array
    target_y: Array
    target_source: str
    geometry: dict[str, Any]
    encircle_radius_m: float | None
    end_s: float


def _arr(values: list[float]) -> Array:
    return np.asarray(values, dtype=np.float64)


def _num(payload: dict[str, Any], key: str) -> float:
    value = payload.get(key)
    return float(value) if isinstance(value, (int, float)) else math.nan


def load_run(rec: Recording, encircle_radius_m: float | None = None) -> RunData:
    robots: dict[str, RobotSeries] = {}
    for rid in rec.robots():
        poses = []
        for m in rec.on(sink.topic(rid, sink.POSE)):
            try:
                p = decode_pose_in_frame(m.data)
            except WireError:
                continue
            poses.append((m.stamp_s, p.x_m, p.y_m, p.yaw_rad))
        cmds = [(t, _num(p, "linear_mps"), _num(p, "angular_radps")) for t, p in rec.json_on(sink.topic(rid, sink.WHEEL_COMMAND))]
        modes = [(t, str(p.get("mode", "?"))) for t, p in rec.json_on(sink.topic(rid, sink.MODE))]
        dets = [(t, bool(p.get("detected"))) for t, p in rec.json_on(sink.topic(rid, sink.TARGET))]
        ests = [(t, _num(p, "x_m"), _num(p, "y_m")) for t, p in rec.json_on(sink.topic(rid, sink.ESTIMATE))]
        robots[rid] = RobotSeries(
            _arr([p[0] for p in poses]), _arr([p[1] for p in poses]), _arr([p[2] for p in poses]), _arr([p[3] for p in poses]),
            _arr([c[0] for c in cmds]), _arr([c[1] for c in cmds]), _arr([c[2] for c in cmds]),
            modes, _arr([d[0] for d in dets]), np.asarray([d[1] for d in dets], dtype=bool),
            _arr([e[0] for e in ests]), _arr([e[1] for e in ests]), _arr([e[2] for e in ests]),
        )
    truth = [(t, _num(p, "x_m"), _num(p, "y_m")) for t, p in rec.json_on("/world/target")]
    source = "/world/target"
    if not truth:
        source = "estimate"
        truth = sorted((float(t), float(x), float(y)) for r in robots.values() for t, x, y in zip(r.est_t, r.est_x, r.est_y))
    scenes = rec.json_on("/world/scene")
    radius = encircle_radius_m
    if radius is None:
        text = rec.metadata.get("qbotd", {}).get("encircle_radius_m")
        radius = float(text) if text else None
    end_s = rec.messages[-1].stamp_s if rec.messages else 0.0
    return RunData(
        robots, _arr([p[0] for p in truth]), _arr([p[1] for p in truth]), _arr([p[2] for p in truth]),
        source, scenes[-1][1] if scenes else {}, radius, end_s,
    )


@dataclass
class FigureInfo:
    name: str
    path: Path
    axes: list[dict[str, Any]] = field(default_factory=list)
    """Per axes: title, xlim, ylim, and ``data`` = [xmin, xmax, ymin, ymax] of what is plotted."""


def _axes_info(ax: Any) -> dict[str, Any]:
    xs: list[float] = []
    ys: list[float] = []
    for line in ax.get_lines():
        x = np.asarray(line.get_xdata(), dtype=np.float64)
        y = np.asarray(line.get_ydata(), dtype=np.float64)
        if line.get_gid() == "reference":
            continue
        ok = np.isfinite(x) & np.isfinite(y)
        xs.extend(x[ok].tolist())
        ys.extend(y[ok].tolist())
    data = [min(xs), max(xs), min(ys), max(ys)] if xs else []
    return {"title": ax.get_title(), "xlim": list(ax.get_xlim()), "ylim": list(ax.get_ylim()), "data": data}


def _save(fig: Any, out_dir: Path, name: str) -> FigureInfo:
    path = out_dir / f"{name}.png"
    fig.savefig(path, dpi=100)
    info = FigureInfo(name, path, [_axes_info(ax) for ax in fig.axes if ax.get_visible() and ax.has_data()])
    import matplotlib.pyplot as plt

    plt.close(fig)
    return info


def _figure(rows: int, cols: int = 1, height: float = 3.0) -> tuple[Any, Any]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, cols, figsize=(9, max(3.0, height * rows)), squeeze=False)
    # fixed margins: constrained layout costs more than the drawing itself
    fig.subplots_adjust(left=0.09, right=0.86 if cols == 1 else 0.97, top=1 - 0.35 / max(3.0, height * rows),
                        bottom=0.6 / max(3.0, height * rows), hspace=0.55, wspace=0.25)
    return fig, axes


def plot_paths(run: RunData, out_dir: Path) -> FigureInfo:
    fig, axes = _figure(1, height=7.0)
    ax = axes[0][0]
    for rid, r in run.robots.items():
        if r.x.size:
            (line,) = ax.plot(r.x, r.y, label=rid, linewidth=1.5)
            ax.plot(r.x[:1], r.y[:1], "o", color=line.get_color())
            ax.plot(r.x[-1:], r.y[-1:], "s", color=line.get_color())
    if run.target_x.size:
        ax.plot(run.target_x, run.target_y, "--", color="goldenrod", linewidth=2, label=f"target ({run.target_source})")
    _draw_geometry(ax, run.geometry)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set(title="Paths", xlabel="x (m)", ylabel="y (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    return _save(fig, out_dir, "paths")


def _draw_geometry(ax: Any, geometry: dict[str, Any]) -> None:
    chamber = geometry.get("chamber")
    if isinstance(chamber, dict):
        a = np.linspace(0, 2 * np.pi, 200)
        cx, cy, r = (float(chamber[k]) for k in ("x_m", "y_m", "radius_m"))
        ax.plot(cx + r * np.cos(a), cy + r * np.sin(a), color="grey", linewidth=2, label="chamber wall", gid="reference")
    room = geometry.get("room")
    if isinstance(room, dict):
        x0, y0, x1, y1 = (float(room[k]) for k in ("min_x_m", "min_y_m", "max_x_m", "max_y_m"))
        ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], color="grey", linewidth=2, label="room", gid="reference")
    for box in geometry.get("boxes", ()) or ():
        bx, by, sx, sy = (float(box[k]) for k in ("x_m", "y_m", "size_x_m", "size_y_m"))
        ax.add_patch(_rect(bx - sx / 2, by - sy / 2, sx, sy))


def _rect(x: float, y: float, w: float, h: float) -> Any:
    from matplotlib.patches import Rectangle

    return Rectangle((x, y), w, h, color="sienna", alpha=0.5)


def measured_speeds(r: RobotSeries) -> tuple[Array, Array, Array]:
    """(t, v m/s, ω rad/s) from consecutive poses (midpoint times)."""
    if r.pose_t.size < 2:
        return _arr([]), _arr([]), _arr([])
    dt = np.diff(r.pose_t)
    ok = dt > 1e-6
    v = np.hypot(np.diff(r.x), np.diff(r.y))[ok] / dt[ok]
    w = np.angle(np.exp(1j * np.diff(r.theta)))[ok] / dt[ok]
    t = (r.pose_t[1:] + r.pose_t[:-1])[ok] / 2
    return t, v, w


def plot_speeds(run: RunData, out_dir: Path) -> FigureInfo:
    n = max(1, len(run.robots))
    fig, axes = _figure(n, 2, height=2.6)
    for i, (rid, r) in enumerate(run.robots.items()):
        t, v, w = measured_speeds(r)
        for ax, cmd, meas, label, unit in ((axes[i][0], r.cmd_v, v, "linear", "m/s"), (axes[i][1], r.cmd_w, w, "angular", "rad/s")):
            if r.cmd_t.size:
                ax.plot(r.cmd_t, cmd, label="commanded", linewidth=1.2)
            if t.size:
                ax.plot(t, meas, label="measured (pose)", linewidth=0.8, alpha=0.8)
            ax.set(title=f"{rid} {label} speed", xlabel="time (s)", ylabel=unit)
            ax.grid(True, alpha=0.3)
            ax.legend(loc="upper right", fontsize="small")
    return _save(fig, out_dir, "speeds")


def plot_modes(run: RunData, out_dir: Path) -> FigureInfo:
    fig, axes = _figure(1, height=max(2.0, 0.6 * len(run.robots) + 1.5))
    ax = axes[0][0]
    names = sorted({m for r in run.robots.values() for _, m in r.modes})
    colors = {m: f"C{i % 10}" for i, m in enumerate(names)}
    for row, (rid, r) in enumerate(run.robots.items()):
        for k, (t0, mode) in enumerate(r.modes):
            t1 = r.modes[k + 1][0] if k + 1 < len(r.modes) else run.end_s
            ax.broken_barh([(t0, max(t1 - t0, 1e-3))], (row - 0.4, 0.8), facecolors=colors[mode])
        if r.modes:  # invisible: records the timeline's time range in figures.json
            ax.plot([r.modes[0][0], run.end_s], [row, row], alpha=0.0)
    ax.set_yticks(range(len(run.robots)), list(run.robots))
    ax.set(title="Mode timeline", xlabel="time (s)")
    from matplotlib.patches import Patch

    ax.legend(handles=[Patch(color=c, label=m) for m, c in colors.items()], loc="upper left", bbox_to_anchor=(1.0, 1.0))
    return _save(fig, out_dir, "modes")


def encirclement_errors(run: RunData) -> dict[str, tuple[Array, Array, Array]]:
    """Per robot (t, radius error m, spacing error deg) at its pose times; NaN where undefined."""
    out: dict[str, tuple[Array, Array, Array]] = {}
    if run.target_t.size == 0 or not run.robots:
        return out
    ids = list(run.robots)
    angles: dict[str, tuple[Array, Array]] = {}
    for rid in ids:
        r = run.robots[rid]
        tx = np.interp(r.pose_t, run.target_t, run.target_x)
        ty = np.interp(r.pose_t, run.target_t, run.target_y)
        dist = np.hypot(r.x - tx, r.y - ty)
        radius_err = dist - run.encircle_radius_m if run.encircle_radius_m else np.full_like(dist, np.nan)
        angles[rid] = (r.pose_t, np.arctan2(r.y - ty, r.x - tx))
        out[rid] = (r.pose_t, radius_err, np.full_like(dist, np.nan))
    if len(ids) >= 2:
        ideal = 360.0 / len(ids)
        for rid in ids:
            t, own = angles[rid]
            others = [np.interp(t, angles[o][0], np.unwrap(angles[o][1])) for o in ids if o != rid and angles[o][0].size]
            if not others:
                continue
            gaps = np.stack([np.mod(o - own, 2 * np.pi) for o in others])
            spacing = np.degrees(gaps.min(axis=0)) - ideal
            out[rid] = (out[rid][0], out[rid][1], spacing)
    return out


def plot_encirclement(run: RunData, out_dir: Path) -> FigureInfo:
    fig, axes = _figure(2, height=3.0)
    errors = encirclement_errors(run)
    for rid, (t, radius_err, spacing_err) in errors.items():
        axes[0][0].plot(t, radius_err, label=rid, linewidth=1.2)
        axes[1][0].plot(t, spacing_err, label=rid, linewidth=1.2)
    radius = f"{run.encircle_radius_m:g} m" if run.encircle_radius_m else "unknown radius"
    axes[0][0].set(title=f"Encirclement radius error (radius {radius}, target from {run.target_source})", xlabel="time (s)", ylabel="m")
    axes[1][0].set(title=f"Spacing error (ideal {360 / max(1, len(run.robots)):.0f}°)", xlabel="time (s)", ylabel="degrees")
    for ax in (axes[0][0], axes[1][0]):
        ax.axhline(0.0, color="black", linewidth=0.6, gid="reference")
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper right", fontsize="small")
    return _save(fig, out_dir, "encirclement")


def detection_rate(r: RobotSeries, window_s: float = 1.0) -> tuple[Array, Array]:
    """(window centre s, fraction of frames with a detection) over consecutive windows."""
    if r.det_t.size == 0:
        return _arr([]), _arr([])
    t0 = float(r.det_t[0])
    bins = np.floor((r.det_t - t0) / window_s).astype(int)
    counts = np.bincount(bins)
    hits = np.bincount(bins, weights=r.detected.astype(np.float64))
    ok = counts > 0
    centres = t0 + (np.arange(counts.size) + 0.5) * window_s
    return centres[ok].astype(np.float64), (hits[ok] / counts[ok]).astype(np.float64)


def plot_detection(run: RunData, out_dir: Path) -> FigureInfo:
    fig, axes = _figure(1, height=3.5)
    ax = axes[0][0]
    for rid, r in run.robots.items():
        t, rate = detection_rate(r)
        if t.size:
            ax.step(t, rate, where="mid", label=rid)
    ax.set(title="Detection rate (1 s windows)", xlabel="time (s)", ylabel="fraction of frames", ylim=(-0.05, 1.05))
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="lower right")
    return _save(fig, out_dir, "detection")


def plot_all(rec: Recording, out_dir: Path, encircle_radius_m: float | None = None) -> list[FigureInfo]:
    """Write every figure into ``out_dir`` (created) plus ``figures.json``; return their infos."""
    out_dir.mkdir(parents=True, exist_ok=True)
    run = load_run(rec, encircle_radius_m)
    infos = [fn(run, out_dir) for fn in (plot_paths, plot_speeds, plot_modes, plot_encirclement, plot_detection)]
    summary = {i.name: {"path": str(i.path), "axes": i.axes} for i in infos}
    (out_dir / "figures.json").write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
    return infos
