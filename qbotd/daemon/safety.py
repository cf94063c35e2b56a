"""The daemon's safety paths: contact/drop sensors stop the wheels first, then change the mode; a
camera or vision pipeline that stops delivering is a fault while the robot drives on perception.

:class:`SafetyMonitor` latches the driver's safety callback (on the loop, the moment a sensor
changes) and runs the ``safety`` task: wheels zero at once, telemetry, then ``stopped`` for a
bumper or ``fault`` for a cliff or wheel drop.  :class:`SensingWatch` turns camera stalls and a
hung vision pipeline into faults and lifts the faults it caused when data returns.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable

from qbotd.core.commands import STOP, VelocityCommand
from qbotd.core.logsetup import get_logger
from qbotd.core.robot import SafetyState
from qbotd.daemon.machine import FAULT, STARTUP, ModeMachine
from qbotd.daemon.status import DaemonCounters
from qbotd.drivers.contracts import Base
from qbotd.telemetry import sink as tm
from qbotd.telemetry.sink import TelemetrySink

SAFE_MODES = frozenset({"stopped", "manual", "recalibration"})
"""Modes that may be entered while a safety sensor is active (they never drive forward on their own)."""


def safety_mode(active: list[str]) -> str:
    """Where a safety event leads: ``stopped`` for bumpers only, else ``fault`` (cliff, wheel drop)."""
    return "stopped" if all(name.startswith("bumper") for name in active) else FAULT


class SafetyMonitor:
    """The latest safety state, and the task that reacts to a newly active sensor."""

    def __init__(
        self,
        base: Base,
        sink: TelemetrySink,
        robot_id: str,
        counters: DaemonCounters,
        *,
        mode: Callable[[], str],
        wheels_stopped: Callable[[VelocityCommand], None],
    ) -> None:
        self.base = base
        self.sink = sink
        self.robot_id = robot_id
        self.counters = counters
        self.state = SafetyState()
        self._mode = mode
        self._wheels_stopped = wheels_stopped
        self._key: tuple[str, ...] = ()
        self._event = asyncio.Event()
        self.log = get_logger("daemon", robot_id=robot_id)

    def latch(self, state: SafetyState) -> None:
        """Driver callback (loop thread): latch and wake the safety task at once."""
        was = set(self.state.active())
        self.state = state
        self._key = tuple(state.active())
        # Any newly active sensor is an event, also one rising while another is still active
        # (a cliff while the bumper is pressed must fault, not stay "stopped").
        if set(self._key) - was:
            self._event.set()

    def poll(self, polled: SafetyState) -> None:
        """A periodically read state: latched like a callback when it differs (a missed callback)."""
        if tuple(polled.active()) != self._key:
            self.latch(polled)

    async def run(self, machine: ModeMachine) -> None:
        """The ``safety`` task: wheels zero first, then telemetry, then the mode change."""
        event = self._event
        while True:
            await event.wait()
            event.clear()
            if not self.state.triggered:
                continue
            await self.base.stop()
            self._wheels_stopped(STOP)
            active = self.state.active()
            self.counters.safety_events += 1
            now = asyncio.get_running_loop().time()
            self.sink.record(tm.topic(self.robot_id, tm.SAFETY), now, {"active": active})
            mode = self._mode()
            self.log.warning("safety stop", active=active, mode=mode)
            if mode == STARTUP:
                continue
            target = safety_mode(active)
            if mode not in (target, FAULT):
                machine.request(target, f"safety: {', '.join(active)}")


class SensingWatch:
    """Camera and vision faults: raised while the robot drives on perception, lifted by their source."""

    def __init__(self, machine: ModeMachine, wake: Callable[[], None], log_robot_id: str) -> None:
        self.machine = machine
        self._wake = wake
        self.vision_stalled = False
        """The vision pipeline has held one frame longer than the stall limit."""
        self.log = get_logger("daemon", robot_id=log_robot_id)

    def fault(self, source: str, detail: str) -> None:
        """Camera or vision stopped delivering: fault (wheels stop at the next tick, woken now)
        unless the robot is not driving on perception anyway."""
        if self.machine.mode not in (STARTUP, "stopped", "manual", FAULT):
            self.machine.request(FAULT, f"fault: {source} {detail}")
            self._wake()  # the fault tick stops the wheels now, not at the next period
        self.log.error(f"{source} fault, stopping", reason=detail)

    def resumed(self, source: str, event: str) -> None:
        """Leave a fault this source caused: detection, or back to manual/stopped if that was it."""
        self.log.info(event)
        machine = self.machine
        if machine.mode == FAULT and machine.fault_reason.startswith(f"fault: {source}"):
            resume = machine.resume_mode
            machine.request("detection" if resume not in ("manual", "stopped") else resume, f"event: {event}")

    def watch_vision(self, busy_s: float, fresh: bool, stall_s: float) -> None:
        """Fault when the pipeline hangs on a frame; leave the fault when results return."""
        if not self.vision_stalled and busy_s > stall_s:
            self.vision_stalled = True
            self.fault("vision", f"stalled (a frame in the pipeline for {busy_s:.1f} s)")
        elif self.vision_stalled and fresh:
            self.vision_stalled = False
            self.resumed("vision", "vision results resumed")
