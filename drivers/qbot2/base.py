"""The Kobuki base behind :class:`qbotd.drivers.contracts.Base`.

Commanding follows the reference driver: the current Base Control is (re)sent after every feedback
packet (50 Hz), and also at once when the daemon sends a new command (so command latency is one
write, not up to 20 ms).  On top of that:

- saturation: ω clipped to the angular-speed limit, then both wheels scaled by one factor so neither
  exceeds the wheel-speed limit (curvature kept);
- acceleration limiting of (v, ω) by ``limits.max_linear_accel_mps2`` / ``max_angular_accel_radps2``
  against the last command sent (``stop()`` is exempt: zero at once);
- a command watchdog: no fresh command for ``limits.command_timeout_s`` → the base commands zero by
  itself (the firmware has no timeout of its own);
- safety: on the feedback packet where a bumper, cliff or wheel-drop bit *rises*, the base zeroes its
  command and sends a stop before anything else, then calls the safety listeners; later commands are
  obeyed again (so the daemon can back away in manual mode);
- link loss (no *valid* packet for ``qbot2.link_timeout_s``: bytes with bad checksums, truncated
  packets or noise keep nothing alive): command zeroed, a stop is attempted, the link reconnects
  with backoff; the state is in :meth:`KobukiBase.info`.  While the link is down the bumpers are
  unknown, so nothing but stops is sent.

On every (re)connect it asks for hardware/firmware version and unique id (re-asked each second until
answered) and logs them.  Odometry: :mod:`qbotd.drivers.qbot2.odometry`.
"""

from __future__ import annotations

import asyncio
import math

from qbotd.codecs import kobuki as p
from qbotd.core.errors import QbotdError
from qbotd.core.geometry import Pose2D
from qbotd.core.kinematics import base_wheel_speeds, wheels_to_body
from qbotd.core.logsetup import get_logger
from qbotd.core.robot import BatteryState, DockIr, DriverLimits, Odometry, SafetyState
from qbotd.drivers.contracts import SafetyListener
from qbotd.drivers.qbot2.guard import GuardLink
from qbotd.drivers.qbot2.odometry import KobukiOdometry, OdometryParams
from qbotd.drivers.qbot2.transport import DEFAULT_DEVICE, LinkStatus, SerialLink, resolve_device

_CHARGER_NAMES: dict[int, str] = {
    p.Charger.DISCHARGING: "discharging",
    p.Charger.DOCK_CHARGED: "dock_charged",
    p.Charger.DOCK_CHARGING: "dock_charging",
    p.Charger.ADAPTER_CHARGED: "adapter_charged",
    p.Charger.ADAPTER_CHARGING: "adapter_charging",
}
_EXTRA_ALL = p.RequestExtra.HARDWARE_VERSION | p.RequestExtra.FIRMWARE_VERSION | p.RequestExtra.UNIQUE_ID
_EXTRA_RETRY_S = 1.0


class KobukiUnavailable(QbotdError, ConnectionError):
    """The base did not answer at start-up (no device, wrong port, powered off).

    An ``OSError`` (``ConnectionError``), so callers that report device errors report this one.
    """


def battery_state(basic: p.BasicSensorData) -> BatteryState:
    """Battery voltage, charge estimate and charger state of one Basic Sensor Data sample."""
    volts = basic.battery_v
    name = _CHARGER_NAMES.get(basic.charger, f"unknown_{basic.charger}")
    return BatteryState(
        voltage_v=volts, percent=p.battery_percent(volts), charging=bool(basic.charger & 0x04), charger=name
    )


def safety_state(basic: p.BasicSensorData, stamp_s: float) -> SafetyState:
    """Bumper, cliff and wheel-drop bits of one Basic Sensor Data sample."""
    return SafetyState(
        stamp_s=stamp_s,
        bumper_right=bool(basic.bumper & 0x01),
        bumper_center=bool(basic.bumper & 0x02),
        bumper_left=bool(basic.bumper & 0x04),
        wheel_drop_right=bool(basic.wheel_drop & 0x01),
        wheel_drop_left=bool(basic.wheel_drop & 0x02),
        cliff_right=bool(basic.cliff & 0x01),
        cliff_center=bool(basic.cliff & 0x02),
        cliff_left=bool(basic.cliff & 0x04),
    )


def _approach(current: float, target: float, step: float) -> float:
    if abs(target - current) <= step:
        return target  # exactly: current + (target − current) may truncate one mm/s short
    return current + (step if target > current else -step)


class KobukiBase:
    """A Kobuki on a serial port.  ``start()`` connects and waits for feedback; ``close()`` stops."""

    def __init__(
        self,
        device: str,
        limits: DriverLimits,
        *,
        start_pose: Pose2D = Pose2D(),
        link_timeout_s: float = 0.1,
        startup_timeout_s: float = 2.0,
        guard_timeout_s: float | None = None,
    ) -> None:
        """``guard_timeout_s``: spawn the base guard (:mod:`qbotd.drivers.qbot2.guard`), which
        stops the base when this process stops beating for that long; ``None`` = no guard."""
        self._limits = limits
        self._device = device
        self._guard_timeout_s = guard_timeout_s
        self._guard: GuardLink | None = None
        self._startup_timeout_s = startup_timeout_s
        self._link = SerialLink(device, self._on_data, self._on_status, link_timeout_s=link_timeout_s)
        self._parser = p.PacketParser()
        self._odometry = KobukiOdometry(OdometryParams(wheel_base_m=limits.wheel_base_m), start_pose)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._target = (0.0, 0.0)
        self._command = (0.0, 0.0)
        self._command_s: float | None = None
        self._request_s = -math.inf
        self._safety = SafetyState()
        self._battery: BatteryState | None = None
        self._listeners: list[SafetyListener] = []
        self._versions: dict[str, str] = {}
        self._extra_requested_s = -math.inf
        self._feedback = 0
        self._watchdog_stops = 0
        self._safety_stops = 0
        self._closed = False
        self.last_feedback: p.Feedback | None = None
        self._leds = ("off", "off")
        self._leds_sent = False
        self.sounds_played = 0
        self._first_sample = asyncio.Event()
        self._log = get_logger("qbot2.base")

    # ------------------------------------------------------------------ contract

    @property
    def limits(self) -> DriverLimits:
        return self._limits

    async def start(self) -> None:
        """Open the port and wait for the first sensor packet; raises :class:`KobukiUnavailable`.

        After it returns, odometry, battery and safety hold real readings.
        """
        self._loop = asyncio.get_running_loop()
        if self._guard_timeout_s is not None and self._guard is None:
            try:
                device = resolve_device(self._device)
            except FileNotFoundError:
                device = DEFAULT_DEVICE  # the guard keeps trying to open it, as the link does
            self._guard = GuardLink(device, self._guard_timeout_s)
            self._guard.start()
        await self._link.start()
        try:
            await asyncio.wait_for(self._first_sample.wait(), self._startup_timeout_s)
        except TimeoutError:
            info = self._link.info
            await self._link.close()
            await self._close_guard()
            if info.bytes_received:
                detail = f"{info.bytes_received} bytes but no valid packet: wrong device or baud rate, or a noisy cable"
            else:
                detail = info.last_error or "no feedback bytes"
            raise KobukiUnavailable(
                f"no Kobuki answered on {info.device or 'the serial port'} within "
                f"{self._startup_timeout_s:g} s ({detail}); check the cable, the power switch and qbot2.device"
            )

    async def set_velocity(self, linear_mps: float, angular_radps: float) -> None:
        now = self._now()
        self._request_s = now
        self._target = self._saturate(linear_mps, angular_radps)
        self._send(now)

    async def set_wheel_speeds(self, left_mps: float, right_mps: float) -> None:
        await self.set_velocity(*wheels_to_body(left_mps, right_mps, self._limits.wheel_base_m))

    async def stop(self) -> None:
        self._halt()
        self._request_s = self._now()

    async def read_odometry(self) -> Odometry:
        return self._odometry.current

    async def read_safety(self) -> SafetyState:
        return self._safety

    async def read_battery(self) -> BatteryState:
        if self._battery is None:
            return BatteryState(voltage_v=math.nan, percent=math.nan, charging=False, charger="unknown")
        return self._battery

    def add_safety_listener(self, listener: SafetyListener) -> None:
        self._listeners.append(listener)

    def info(self) -> dict[str, object]:
        stats = self._parser.stats
        return {
            "model": "Kobuki (QBot2 base)",
            **self._link.extra(),
            "hardware_version": self._versions.get("hardware", ""),
            "firmware_version": self._versions.get("firmware", ""),
            "unique_id": self._versions.get("unique_id", ""),
            "feedback_packets": self._feedback,
            "checksum_errors": stats.checksum_errors,
            "bytes_dropped": stats.bytes_dropped,
            "watchdog_stops": self._watchdog_stops,
            "safety_stops": self._safety_stops,
            "command_linear_mps": self._command[0],
            "command_angular_radps": self._command[1],
            "leds": list(self._leds),
            "sounds_played": self.sounds_played,
            **(self._guard.info() if self._guard is not None else {"guard_pid": None, "guard_alive": False}),
        }

    async def close(self) -> None:
        """Send a stop and close the port.  Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._halt()
        await asyncio.sleep(0.005)  # let the stop reach the wire before the port goes
        await self._link.close()
        await self._close_guard()

    async def _close_guard(self) -> None:
        guard, self._guard = self._guard, None
        if guard is not None:
            await asyncio.to_thread(guard.close)  # it writes its last stops and exits

    # ------------------------------------------------------------------ signals, dock

    async def set_leds(self, led1: str, led2: str) -> None:
        """LED1/LED2 (``off``, ``green``, ``red``, ``orange``); re-sent after every reconnect,
        since a rebooted base comes up with them off."""
        packet = p.led_output(led1, led2)
        if (led1, led2) != self._leds or not self._leds_sent:
            self._leds = (led1, led2)
            self._leds_sent = self.send(packet)

    async def play_sound(self, sequence: str) -> None:
        """One of the base's built-in sound sequences (``on``, ``error``, …)."""
        if self.send(p.sound_sequence_named(sequence)):
            self.sounds_played += 1

    async def read_dock_ir(self) -> DockIr:
        fb = self.last_feedback
        ir = fb.docking_ir if fb is not None else None
        stamp = self._odometry.current.stamp_s
        return DockIr(stamp, ir.right, ir.central, ir.left) if ir is not None else DockIr(stamp)

    # ------------------------------------------------------------------ extras

    @property
    def link_status(self) -> LinkStatus:
        return self._link.status

    def send(self, *sub_payloads: bytes) -> bool:
        """Send raw command sub-payloads (sound, LEDs, gains) in one packet."""
        return self._link.write(p.command_packet(*sub_payloads))

    # ------------------------------------------------------------------ internals

    def _now(self) -> float:
        loop = self._loop or asyncio.get_running_loop()
        return loop.time()

    def _saturate(self, linear_mps: float, angular_radps: float) -> tuple[float, float]:
        left, right, _ = base_wheel_speeds(linear_mps, angular_radps, self._limits)
        return wheels_to_body(left, right, self._limits.wheel_base_m)

    def _halt(self) -> None:
        self._target = self._command = (0.0, 0.0)
        self._command_s = self._now()
        self._write_command()

    def _write_command(self) -> None:
        v, w = self._command
        self._link.write(p.velocity_packet(v, w, self._limits.wheel_base_m))
        if self._guard is not None:
            self._guard.beat()  # this loop is alive: the guard keeps out of the way

    def _send(self, now: float) -> None:
        """Ramp the command toward the target, apply the watchdog, write it.

        While the link is not up (no feedback), only stops are sent: a base that does not talk
        to us is not one to drive.
        """
        if self._link.status is not LinkStatus.UP:
            self._halt()
            return
        if now - self._request_s > self._limits.command_timeout_s and self._target != (0.0, 0.0):
            self._target = self._command = (0.0, 0.0)
            self._watchdog_stops += 1
            self._log.warning("command_watchdog_stop", timeout_s=self._limits.command_timeout_s)
        dt = 0.0 if self._command_s is None else min(max(now - self._command_s, 0.0), 0.1)
        v = _approach(self._command[0], self._target[0], self._limits.max_linear_accel_mps2 * dt)
        w = _approach(self._command[1], self._target[1], self._limits.max_angular_accel_radps2 * dt)
        self._command, self._command_s = (v, w), now
        self._write_command()

    def _on_status(self, status: LinkStatus) -> None:
        if status is LinkStatus.UP:
            self._odometry.reset()
            self._extra_requested_s = -math.inf
            self._leds_sent = False
            self._log.info("kobuki_link_up", device=self._link.info.device)
        elif status is LinkStatus.LOST:
            self._halt()
            self._parser.reset()  # the next connection starts on a packet boundary
            self._log.debug("kobuki_link_lost", device=self._link.info.device)

    def _on_data(self, data: bytes, arrival_s: float) -> None:
        for payload in self._parser.feed(data):
            self._link.packet_received(arrival_s)  # checksum verified: the link is alive
            self._on_feedback(p.decode_feedback(payload), arrival_s)

    def _on_feedback(self, fb: p.Feedback, arrival_s: float) -> None:
        self.last_feedback = fb
        self._feedback += 1
        self._record_versions(fb)
        if fb.basic is not None:
            odom = self._odometry.update(fb.basic, fb.inertial, arrival_s)
            self._battery = battery_state(fb.basic)
            self._update_safety(safety_state(fb.basic, odom.stamp_s))
            self._first_sample.set()
        self._send(arrival_s)
        self._request_extras(arrival_s)
        if not self._leds_sent and self._leds != ("off", "off"):
            self._leds_sent = self.send(p.led_output(*self._leds))

    def _update_safety(self, state: SafetyState) -> None:
        previous = self._safety
        self._safety = state
        if state.active() == previous.active():
            return
        if state.triggered and set(state.active()) - set(previous.active()):
            self._halt()
            self._safety_stops += 1
        self._log.warning("kobuki_safety", active=state.active())
        for listener in list(self._listeners):
            try:
                listener(state)
            except Exception:  # a listener's bug must not stop the serial reader
                self._log.exception("safety_listener_failed")

    def _record_versions(self, fb: p.Feedback) -> None:
        found = {
            "hardware": fb.hardware_version,
            "firmware": fb.firmware_version,
            "unique_id": fb.unique_id,
        }
        for key, value in found.items():
            if value is not None and self._versions.get(key) != str(value):
                self._versions[key] = str(value)
                self._log.info("kobuki_identity", **{key: str(value)})

    def _request_extras(self, now: float) -> None:
        if len(self._versions) == 3 or now - self._extra_requested_s < _EXTRA_RETRY_S:
            return
        self._extra_requested_s = now
        self._link.write(p.command_packet(p.request_extra(_EXTRA_ALL)))
