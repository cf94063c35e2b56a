"""The daemon's ``status`` reply and telemetry payloads: plain JSON-able dicts, SI units in the keys.

:func:`build_status` reads the daemon through :class:`StatusSource`, the read-only view it needs
(the :class:`~qbotd.daemon.app.Daemon` is one), so this module does not import the daemon.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from qbotd import __version__
from qbotd.behaviors.modes import TargetMemory
from qbotd.config.robot import RobotConfig
from qbotd.core.commands import VelocityCommand
from qbotd.core.logsetup import log_stats
from qbotd.core.observation import ObstacleReport, TargetObservation
from qbotd.core.robot import BatteryState, Odometry, SafetyState
from qbotd.daemon.capture import CameraCapture
from qbotd.daemon.control_loop import ControlLoop, percentile
from qbotd.daemon.machine import FAULT, ModeMachine
from qbotd.daemon.vision_task import Processed, VisionWorker
from qbotd.drivers.contracts import Driver


@dataclass(slots=True)
class DaemonCounters:
    """Event counts a ``status`` reply shows."""

    safety_events: int = 0
    recalibrations: int = 0
    nonfinite_commands: int = 0
    calibration_save_errors: int = 0


class StatusSource(Protocol):
    """What :func:`build_status` reads (the daemon's state, read-only)."""

    @property
    def robot_id(self) -> str: ...
    @property
    def config(self) -> RobotConfig: ...
    @property
    def driver(self) -> Driver: ...
    @property
    def has_camera(self) -> bool: ...
    @property
    def capture(self) -> CameraCapture | None: ...
    @property
    def vision(self) -> VisionWorker | None: ...
    @property
    def camera_stalled(self) -> bool: ...
    @property
    def vision_stalled(self) -> bool: ...
    @property
    def machine(self) -> ModeMachine | None: ...
    @property
    def mode(self) -> str: ...
    @property
    def ready(self) -> bool: ...
    @property
    def started_s(self) -> float: ...
    @property
    def latest(self) -> Processed | None: ...
    @property
    def memory(self) -> TargetMemory: ...
    @property
    def odometry(self) -> Odometry | None: ...
    @property
    def battery(self) -> BatteryState | None: ...
    @property
    def safety(self) -> SafetyState: ...
    @property
    def last_command(self) -> VelocityCommand: ...
    @property
    def last_wheels(self) -> tuple[float, float]: ...
    @property
    def loop(self) -> ControlLoop: ...
    @property
    def counters(self) -> DaemonCounters: ...
    @property
    def status_sections(self) -> Mapping[str, Callable[[], Any]]: ...
    @property
    def sink(self) -> object: ...
    @property
    def calibration_save_error(self) -> str: ...
    def calibration_path(self) -> Path: ...


def target_dict(t: TargetObservation) -> dict[str, Any]:
    return {
        "detected": t.detected,
        "stamp_s": t.stamp_s,
        "bearing_rad": t.bearing_rad,
        "range_m": t.range_m,
        "x_m": t.x_m,
        "y_m": t.y_m,
        "u_px": t.u_px,
        "v_px": t.v_px,
        "radius_px": t.radius_px,
        "confidence": t.confidence,
        "processing_ms": t.processing_ms,
        "reason": t.reason,
    }


def obstacles_dict(o: ObstacleReport) -> dict[str, Any]:
    return {
        "nearest_m": o.nearest_m,
        "nearest_bearing_rad": o.nearest_bearing_rad,
        "sectors_free": list(o.sectors_free),
        "sector_bearings_rad": list(o.sector_bearings_rad),
        "valid_fraction": o.valid_fraction,
    }


def _camera(d: StatusSource) -> dict[str, Any]:
    capture, vision = d.capture, d.vision
    return {
        "kind": d.config.camera.kind if d.has_camera else "none",
        "frames": capture.received if capture else 0,
        "dropped_frames": capture.frames.dropped if capture else 0,
        "frame_errors": vision.frame_errors if vision else 0,
        "repeated_frames": capture.repeated if capture else 0,
        "invalid_streak": vision.invalid_streak if vision else 0,
        "camera_errors": capture.errors if capture else 0,
        "stalls": capture.stalls if capture else 0,
        "stalled": d.camera_stalled,
        "vision_stalled": d.vision_stalled,
        "processed": vision.processed if vision else 0,
        "vision_ms_p50": percentile(vision.vision_ms, 50) if vision else None,
        "vision_ms_p99": percentile(vision.vision_ms, 99) if vision else None,
        "vision_latency_ms_p99": percentile(vision.latency_s, 99) * 1000.0 if vision else None,
        "perceptions_dropped": vision.perceptions.dropped if vision else 0,
        # A camera that reports device facts (the Kinect: status, capture process, restarts).
        "device": device_info() if callable(device_info := getattr(d.driver.camera, "info", None)) else None,
    }


def telemetry_status(sink: object) -> list[dict[str, Any]]:
    """One row per recording/streaming sink that keeps counters (a tee's members each)."""
    members = getattr(sink, "sinks", None)
    if members is not None:
        return [row for member in members for row in telemetry_status(member)]
    stats = getattr(sink, "stats", None)
    if not callable(stats):
        return []
    s = stats()
    return [{
        "sink": type(sink).__name__, "written": s.written, "errors": s.errors, "last_error": s.last_error,
        "dropped": s.dropped_queue + s.dropped_images + s.dropped_full, "disk_full": s.disk_full,
        "summary_missing": s.summary_missing, "files": s.files[-1:],
    }]


def build_status(d: StatusSource) -> dict[str, Any]:
    """The ``status`` reply (fields documented in docs/daemon.md)."""
    now = asyncio.get_running_loop().time()
    machine = d.machine
    latest = d.latest
    last_seen = d.memory.last
    battery = d.battery
    camera = _camera(d)
    result: dict[str, Any] = {
        "robot_id": d.robot_id,
        "version": __version__,
        "driver": d.driver.name,
        "mode": d.mode,
        "mode_since_s": now - machine.since_s if machine else 0.0,
        "mode_cause": machine.cause if machine else "",
        "previous_mode": machine.previous if machine else "",
        "fault": machine.fault_reason if machine and d.mode == FAULT else "",
        "ready": d.ready,
        "uptime_s": now - d.started_s,
        "modes": sorted(name for name, spec in machine.specs.items() if spec.operator) if machine else [],
        "pose": d.odometry.pose.as_dict() if d.odometry else None,
        "pose_frame": d.odometry.frame_id if d.odometry else None,
        "target": {**target_dict(latest.perception.target), "age_s": now - latest.done_s} if latest else None,
        "last_seen_age_s": now - last_seen.stamp_s if last_seen else None,
        "command": {
            "linear_mps": d.last_command.linear_mps,
            "angular_radps": d.last_command.angular_radps,
            "left_mps": d.last_wheels[0],
            "right_mps": d.last_wheels[1],
        },
        "loop": d.loop.stats.summary(),
        "battery": (
            {"voltage_v": battery.voltage_v, "percent": battery.percent, "charging": battery.charging}
            if battery
            else None
        ),
        "safety": {"triggered": d.safety.triggered, "active": d.safety.active(), "events": d.counters.safety_events},
        "camera": camera,
        "base": d.driver.base.info(),
        "dropped_frames": camera["dropped_frames"],
        "recalibrations": d.counters.recalibrations,
        "log": log_stats(),
        "telemetry": telemetry_status(d.sink),
        "calibration": {
            "path": str(d.calibration_path()),
            "save_errors": d.counters.calibration_save_errors,
            "last_save_error": d.calibration_save_error,
        },
    }
    for key, provider in d.status_sections.items():
        result[key] = provider()
    return result
