"""Recalibration mode's work: the robot stands still, a ``Recalibrator`` learns the ball's colour
from the frames, and the result is applied to the running pipeline and saved.

Everything that touches the pipeline or the recalibrator runs on the vision thread
(:meth:`~qbotd.daemon.vision_task.VisionWorker.call`), one call at a time, after the frame's
perception was published.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from qbotd.config.robot import RobotConfig
from qbotd.core.errors import ConfigError
from qbotd.core.logsetup import get_logger
from qbotd.core.robot import RgbdFrame
from qbotd.daemon.machine import PREVIOUS, ModeMachine
from qbotd.daemon.status import DaemonCounters
from qbotd.daemon.vision_task import Processed, VisionWorker
from qbotd.drivers.contracts import Camera

GIVE_UP_FRAMES = 10
"""Frames without a result after which recalibration ends and the thresholds are kept."""


def calibration_path(config: RobotConfig, out: Path | None, socket_path: Path) -> Path:
    """Where a recalibration saves: ``out``, else ``vision.calibration_file``, else next to the socket."""
    if out is not None:
        return out
    if config.vision.calibration_file:
        return Path(config.vision.calibration_file)
    return socket_path.with_name(f"qbotd-{config.robot.id}.calibration.toml")


class Recalibration:
    """One robot's recalibration: started on entering the mode, fed after each processed frame."""

    def __init__(
        self,
        config: Callable[[], RobotConfig],
        camera: Camera | None,
        counters: DaemonCounters,
        *,
        path: Callable[[], Path],
        settle_s: float,
    ) -> None:
        self.config = config
        self.camera = camera
        self.counters = counters
        self.path = path
        self.settle_s = settle_s
        """Frames are ignored for this long after entry (the robot is still braking)."""
        self._recalibrator: Any = None
        self._since_s = 0.0
        self.save_error = ""
        """Why the last recalibration could not be saved ("" = it was, or none ran)."""
        self.log = get_logger("daemon", robot_id=config().robot.id)

    @property
    def active(self) -> bool:
        return self._recalibrator is not None

    def start(self, now: float) -> None:
        from qbotd.perception.calibration import Recalibrator

        config = self.config()  # the current one: live parameters may have changed it
        intrinsics = self.camera.intrinsics if self.camera is not None else config.camera.intrinsics()
        self._recalibrator = Recalibrator(config.vision, intrinsics, config.camera.mount())
        self._since_s = now
        self.counters.recalibrations += 1

    def cancel(self) -> None:
        self._recalibrator = None

    async def step(self, frame: RgbdFrame, processed: Processed, vision: VisionWorker, machine: ModeMachine) -> None:
        """After a processed frame while recalibrating: feed the recalibrator, apply its result."""
        from qbotd.perception.calibration import save_calibration

        recal, pipeline = self._recalibrator, vision.pipeline
        if recal is None or pipeline is None:
            return
        if processed.done_s - self._since_s < self.settle_s:
            return
        await vision.call(recal.add, frame, processed.perception.target)
        cal = await vision.call(recal.result)
        if self._recalibrator is not recal:
            return
        if cal is None:
            if recal.frames >= GIVE_UP_FRAMES:
                self._recalibrator = None
                machine.request(PREVIOUS, "event: recalibration found no target, thresholds kept")
            return
        self._recalibrator = None
        await vision.call(pipeline.apply_calibration, cal)
        path = self.path()
        try:
            await vision.call(save_calibration, cal, path)
        except (ConfigError, OSError) as exc:
            # A full disk must not crash the daemon (recalibration recurs by itself): the new
            # thresholds are in use, only the file is stale; status says so.
            self.counters.calibration_save_errors += 1
            self.save_error = str(exc)
            self.log.warning("calibration not saved", path=str(path), error=str(exc))
        else:
            self.save_error = ""
        self.log.info("recalibrated", frames=recal.frames, path=str(path))
        machine.request(PREVIOUS, f"event: recalibrated from {recal.frames} frames")
