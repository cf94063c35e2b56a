"""Closed-loop trajectory tracking on the fake robot's kinematics, plus a continuous-time reference.

The discrete loop is the one the daemon runs: every 1/rate_hz seconds read the pose, evaluate the
reference, compute the law, saturate at the wheels (``limit_command``) and hold the wheel command
for one period on :class:`qbotd.world.kinematics.DiffDrive`, which integrates the arc exactly
(with the base's acceleration limits unless ``accel_limits`` is off).  The continuous reference
integrates the same law, saturation included, with ``scipy.integrate.solve_ivp`` (the seed used
Matlab's ode45) on the ideal unicycle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import numpy.typing as npt

from qbotd.behaviors.tracking import TrackingController, TrajectoryTracker, make_controller, tracking_error
from qbotd.behaviors.trajectories import SEED_START, Trajectory, feasibility
from qbotd.core.geometry import Pose2D
from qbotd.core.kinematics import limit_command
from qbotd.core.robot import DriverLimits
from qbotd.world.kinematics import DiffDrive

FloatArray = npt.NDArray[np.float64]
CONVERGED_M = 0.01
"""Position error below which a run counts as converged, m."""


@dataclass(frozen=True, slots=True)
class TrackConfig:
    """One tracking run.  ``transient_s`` None = the first half of the run is the transient."""

    trajectory: Trajectory
    controller: str = "dfl"
    duration_s: float = 40.0
    rate_hz: float = 50.0
    start: Pose2D = Pose2D(*SEED_START)
    limits: DriverLimits = field(default_factory=DriverLimits)
    accel_limits: bool = True
    zoh_compensation: bool = True
    chamber_radius_m: float | None = None
    transient_s: float | None = None
    zeta: float = 0.7
    a_radps: float = 1.0
    b: float = 3.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0.0):
            raise ValueError(f"rate must be > 0 Hz, got {self.rate_hz}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise ValueError(f"duration must be > 0 s, got {self.duration_s}")
        if self.chamber_radius_m is not None and not (self.chamber_radius_m > 0.0):
            raise ValueError(f"chamber radius must be > 0 m, got {self.chamber_radius_m}")
        if self.transient_s is not None and not (0.0 <= self.transient_s < self.duration_s):
            raise ValueError(f"transient must be in [0, duration), got {self.transient_s}")
        if not all(math.isfinite(v) for v in (self.start.x_m, self.start.y_m, self.start.theta_rad)):
            raise ValueError(f"start pose must be finite, got {self.start}")
        self.make_controller()  # rejects bad zeta / a / b / controller names up front

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def window_start_s(self) -> float:
        return self.duration_s / 2.0 if self.transient_s is None else self.transient_s

    @property
    def plant_limits(self) -> DriverLimits:
        if self.accel_limits:
            return self.limits
        return msgspec.structs.replace(self.limits, max_linear_accel_mps2=math.inf, max_angular_accel_radps2=math.inf)

    def make_controller(self) -> TrackingController:
        return make_controller(self.controller, self.limits.max_wheel_speed_mps, self.zeta, self.a_radps, self.b)

    def center(self) -> tuple[float, float]:
        center: tuple[float, float] = getattr(self.trajectory, "center", (0.0, 0.0))
        return center


@dataclass(frozen=True, slots=True)
class TrackRun:
    """Samples of one run at the control instants t_k (pose at t_k, command held over [t_k, t_k+1))."""

    t_s: FloatArray
    x_m: FloatArray
    y_m: FloatArray
    theta_rad: FloatArray
    xd_m: FloatArray
    yd_m: FloatArray
    linear_mps: FloatArray
    angular_radps: FloatArray
    left_mps: FloatArray
    right_mps: FloatArray
    saturated: npt.NDArray[np.bool_]
    heading_error_rad: FloatArray

    @property
    def error_m(self) -> FloatArray:
        result: FloatArray = np.hypot(self.xd_m - self.x_m, self.yd_m - self.y_m)
        return result


def run_discrete(config: TrackConfig) -> TrackRun:
    """The daemon's loop at ``rate_hz`` on :class:`DiffDrive` (zero-order hold, exact arcs)."""
    n = int(round(config.duration_s * config.rate_hz)) + 1
    dt = config.dt_s
    drive = DiffDrive(config.plant_limits, config.start)
    tracker = TrajectoryTracker(config.trajectory, config.make_controller(), config.limits, config.zoh_compensation)
    cols = np.zeros((10, n))
    saturated = np.zeros(n, dtype=bool)
    for k in range(n):
        t = k * dt
        pose = drive.pose
        ref = config.trajectory.at(t)
        limited = tracker.step(pose, t, dt)
        drive.command_wheels(limited.left_mps, limited.right_mps)
        drive.step(dt)
        v, w = drive.velocity()
        cols[:, k] = (t, pose.x_m, pose.y_m, pose.theta_rad, ref.x_m, ref.y_m, v, w, limited.left_mps, limited.right_mps)
        saturated[k] = limited.saturated
    heading = np.array(
        [tracking_error(Pose2D(x, y, th), config.trajectory.at(t))[2] for t, x, y, th in zip(cols[0], cols[1], cols[2], cols[3])]
    )
    c_t, c_x, c_y, c_th, c_xd, c_yd, c_v, c_w, c_left, c_right = cols
    return TrackRun(c_t, c_x, c_y, c_th, c_xd, c_yd, c_v, c_w, c_left, c_right, saturated, heading)


def run_continuous(config: TrackConfig, t_eval: FloatArray | None = None) -> TrackRun:
    """The same law in continuous time, integrated with ``solve_ivp`` (RK45, tight tolerances).

    The plant is the ideal unicycle with the wheel saturation as a static map (no acceleration
    limits: compare with a discrete run whose ``accel_limits`` is off).
    """
    from scipy.integrate import solve_ivp

    controller = config.make_controller()
    limits = config.limits
    traj = config.trajectory

    def rhs(t: float, state: FloatArray) -> list[float]:
        pose = Pose2D(float(state[0]), float(state[1]), float(state[2]))
        raw, internal_dot = controller.continuous(pose, tuple(float(s) for s in state[3:]), traj.at(t))
        cmd = limit_command(raw, limits).command
        v, w = cmd.linear_mps, cmd.angular_radps
        return [v * math.cos(pose.theta_rad), v * math.sin(pose.theta_rad), w, *internal_dot]

    ref0 = traj.at(0.0)
    y0 = [config.start.x_m, config.start.y_m, config.start.theta_rad, *controller.initial_state(ref0)]
    if t_eval is None:
        t_eval = np.arange(int(round(config.duration_s * config.rate_hz)) + 1) / config.rate_hz
    sol = solve_ivp(rhs, (0.0, float(t_eval[-1])), y0, t_eval=t_eval, rtol=1e-9, atol=1e-11, max_step=config.dt_s)
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    n = len(sol.t)
    cols = np.zeros((8, n))
    saturated = np.zeros(n, dtype=bool)
    heading = np.zeros(n)
    for k in range(n):
        t = float(sol.t[k])
        pose = Pose2D(float(sol.y[0, k]), float(sol.y[1, k]), float(sol.y[2, k]))
        ref = traj.at(t)
        raw, _ = controller.continuous(pose, tuple(float(s) for s in sol.y[3:, k]), ref)
        limited = limit_command(raw, limits)
        cols[:, k] = (t, pose.x_m, pose.y_m, pose.theta_rad, ref.x_m, ref.y_m, limited.command.linear_mps, limited.command.angular_radps)
        saturated[k] = limited.saturated
        heading[k] = tracking_error(pose, ref)[2]
    return TrackRun(
        cols[0], cols[1], cols[2], cols[3], cols[4], cols[5], cols[6], cols[7],
        np.zeros(n), np.zeros(n), saturated, heading,
    )


def convergence_time(t_s: FloatArray, error_m: FloatArray, threshold_m: float = CONVERGED_M) -> float | None:
    """First time after which the error stays below ``threshold_m`` (None if it ends above)."""
    above = np.nonzero(error_m >= threshold_m)[0]
    if len(above) == 0:
        return float(t_s[0])
    last = int(above[-1])
    return None if last == len(t_s) - 1 else float(t_s[last + 1])


def decay_rate(t_s: FloatArray, error: FloatArray, t0_s: float, t1_s: float) -> float:
    """Exponential decay rate (1/s) of the error's forward envelope sup_{s ≥ t} |e(s)| over [t0, t1].

    A least-squares line through log(envelope); for e ~ exp(−σt)·(oscillation) this gives σ.
    """
    envelope = np.maximum.accumulate(np.abs(error)[::-1])[::-1]
    mask = (t_s >= t0_s) & (t_s <= t1_s) & (envelope > 0)
    slope, _ = np.polyfit(t_s[mask], np.log(envelope[mask]), 1)
    return float(-slope)


def start_with_error(trajectory: Trajectory, e1_m: float, e2_m: float, e3_rad: float) -> Pose2D:
    """The robot pose whose robot-frame tracking error to the reference at t = 0 is (e1, e2, e3)."""
    ref = trajectory.at(0.0)
    th = ref.theta_rad - e3_rad
    c, s = math.cos(th), math.sin(th)
    return Pose2D(ref.x_m - (c * e1_m - s * e2_m), ref.y_m - (s * e1_m + c * e2_m), th)


ERROR_GRID: tuple[tuple[float, float, float], ...] = tuple(
    (e1, e2, e3)
    for e1 in (-1.0, 0.0, 1.0)
    for e2 in (-1.0, 0.0, 1.0)
    for e3 in (-math.pi / 2, 0.0, math.pi / 2)
    if (e1, e2, e3) != (0.0, 0.0, 0.0)
)
"""The 26 non-zero corners, edge and face centres of the box (±1 m, ±1 m, ±π/2)."""


def region_of_attraction(
    config: TrackConfig,
    controllers: tuple[str, ...] = ("linear", "nonlinear"),
    errors: tuple[tuple[float, float, float], ...] = ERROR_GRID,
    continuous: bool = False,
) -> dict[str, Any]:
    """Which initial errors (e1, e2, e3) each law converges from on ``config``'s reference.

    Every start runs ``config`` (duration, limits, rate) with the robot placed at that error; a run
    converged when its final position error is below 1 cm (``CONVERGED_M``).  ``continuous``: use
    the ``solve_ivp`` loop (no discretisation) instead of the daemon's discrete loop.
    """
    report: dict[str, Any] = {
        "trajectory": config.trajectory.name,
        "duration_s": config.duration_s,
        "accel_limits": config.accel_limits,
        "wheel_limit_mps": config.limits.max_wheel_speed_mps,
        "loop": "solve_ivp" if continuous else f"discrete {config.rate_hz:g} Hz",
        "starts": len(errors),
        "controllers": {},
    }
    for name in controllers:
        failed: list[list[float]] = []
        for e in errors:
            run_config = replace(config, controller=name, start=start_with_error(config.trajectory, *e))
            run = run_continuous(run_config) if continuous else run_discrete(run_config)
            final = float(run.error_m[-1])
            if not final < CONVERGED_M:
                failed.append([*e, final])
        report["controllers"][name] = {"converged": len(errors) - len(failed), "failed": failed}
    return report


def metrics(config: TrackConfig, run: TrackRun, reference: TrackRun | None = None) -> dict[str, Any]:
    """The JSON report of one run (see docs/control.md for every key)."""
    err = run.error_m
    window = run.t_s >= config.window_start_s
    wheels = np.maximum(np.abs(run.left_mps), np.abs(run.right_mps))
    feas = feasibility(config.trajectory, config.limits)
    result: dict[str, Any] = {
        "trajectory": config.trajectory.name,
        "controller": config.controller,
        "duration_s": config.duration_s,
        "rate_hz": config.rate_hz,
        "accel_limits": config.accel_limits,
        "zoh_compensation": config.zoh_compensation,
        "start": config.start.as_dict(),
        "rms_error_m": float(np.sqrt(np.mean(err[window] ** 2))),
        "rms_window_s": [config.window_start_s, config.duration_s],
        "max_error_m": float(err.max()),
        "final_error_m": float(err[-1]),
        "final_heading_error_rad": float(run.heading_error_rad[-1]),
        "convergence_time_s": convergence_time(run.t_s, err),
        "saturated_fraction": float(np.mean(run.saturated)),
        "max_speed_mps": float(np.max(np.abs(run.linear_mps))),
        "max_wheel_speed_mps": float(wheels.max()),
        "wheel_limit_mps": config.limits.max_wheel_speed_mps,
        "feasible": feas.feasible,
        "feasibility": {
            "peak_wheel_mps": feas.peak_wheel_mps,
            "peak_speed_mps": feas.peak_speed_mps,
            "peak_angular_radps": feas.peak_angular_radps,
            "reason": feas.reason,
        },
    }
    if config.chamber_radius_m is not None:
        cx, cy = config.center()
        reach = np.hypot(run.x_m - cx, run.y_m - cy) + config.limits.robot_radius_m
        result["chamber_radius_m"] = config.chamber_radius_m
        result["min_wall_clearance_m"] = float(config.chamber_radius_m - reach.max())
        result["wall_contact"] = bool(reach.max() >= config.chamber_radius_m)
    if reference is not None:
        result["reference_max_deviation_m"] = float(np.hypot(run.x_m - reference.x_m, run.y_m - reference.y_m).max())
        result["reference_final_error_m"] = float(reference.error_m[-1])
        if config.accel_limits:
            result["reference_note"] = (
                "solve_ivp integrates the ideal unicycle (no acceleration limits); "
                "the deviation measures discretisation only with --no-accel-limits"
            )
    return result


def plot(config: TrackConfig, run: TrackRun, path: Path, reference: TrackRun | None = None) -> list[Path]:
    """Seed Figs 3–10: ``path`` = robot path vs reference (+ chamber wall); ``*-speeds`` = v, ω vs t."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    title = f"{config.trajectory.name} · {config.controller} · {config.rate_hz:g} Hz"
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(run.xd_m, run.yd_m, "--", color="tab:gray", label="reference")
    ax.plot(run.x_m, run.y_m, color="tab:blue", label=f"robot ({config.rate_hz:g} Hz loop)")
    if reference is not None:
        ax.plot(reference.x_m, reference.y_m, ":", color="tab:orange", label="solve_ivp")
    ax.plot(run.x_m[0], run.y_m[0], "o", color="tab:green", label="start")
    if config.chamber_radius_m is not None:
        cx, cy = config.center()
        angles = np.linspace(0, 2 * math.pi, 400)
        ax.plot(cx + config.chamber_radius_m * np.cos(angles), cy + config.chamber_radius_m * np.sin(angles), color="k", linewidth=6, alpha=0.6, label="wall")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

    speeds = path.with_name(path.stem + "-speeds" + path.suffix)
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    ax1.plot(run.t_s, run.linear_mps, label="v")
    ax1.set_ylabel("v [m/s]")
    ax2.plot(run.t_s, run.angular_radps, color="tab:red", label="ω")
    ax2.set_ylabel("ω [rad/s]")
    ax3.semilogy(run.t_s, np.maximum(run.error_m, 1e-7), color="tab:purple")
    ax3.axhline(CONVERGED_M, color="k", linestyle=":", linewidth=1)
    ax3.set_ylabel("‖p_d − p‖ [m]")
    ax3.set_xlabel("t [s]")
    for a in (ax1, ax2, ax3):
        a.grid(True, alpha=0.3)
    ax1.set_title(title + " — linear and angular speed")
    fig.tight_layout()
    fig.savefig(speeds, dpi=110)
    plt.close(fig)
    return [path, speeds]
