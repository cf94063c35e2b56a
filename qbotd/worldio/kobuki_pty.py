"""A simulated Kobuki on a pseudo-terminal: the fake hardware edge for the QBot2 driver.

It behaves like the base at the end of the USB cable: it parses real command packets (Base
Control, Request Extra, sounds, GP output, gains), turns (speed, radius) into wheel speeds with the
firmware's 0.230 m wheel base, moves a :class:`~qbotd.world.kinematics.DiffDrive` body (acceleration
limits, saturation, optional seeded noise/slip), and streams real 50 Hz feedback packets — Basic
Sensor Data (16-bit encoders and millisecond clock, both wrapping; bumpers, cliffs, wheel drops,
charger, battery), Docking IR, Inertial (heading, yaw rate), Cliff ADC, Current, Raw Gyro, GP Input —
the default 77-byte packet.  Hardware/firmware version, unique id and controller info are sent
when requested, as the firmware does.  Like the firmware it has no command timeout.

Faults to inject: bumper/cliff/wheel-drop bits, battery voltage and charger state, going silent
(link loss), raw garbage or truncated packets in the stream, and a stream that keeps flowing with
no valid packet in it (:meth:`SimulatedKobuki.set_corrupt`: bad checksums, truncated packets or
header-less noise — bytes that must not keep the link alive).

The production driver opens :attr:`SimulatedKobuki.device` (the pty's slave) exactly like
``/dev/kobuki``.  The simulator runs in its own thread (``select`` on the master, real time), so it
keeps streaming whatever the caller's event loop does.

Run it standalone for manual bring-up::

    python -m qbotd.worldio.kobuki_pty --link /tmp/kobuki
"""

from __future__ import annotations

import argparse
import collections
import math
import os
import select
import signal
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass, field

from qbotd.codecs import kobuki as p
from qbotd.core.geometry import Pose2D
from qbotd.core.robot import DriverLimits
from qbotd.world.kinematics import ActuatorNoise, DiffDrive

PERIOD_S = 0.02
KOBUKI_PHYSICS = DriverLimits(
    max_wheel_speed_mps=0.7,
    wheel_base_m=p.FIRMWARE_WHEEL_BASE_M,
    max_angular_speed_radps=math.pi,
    max_linear_accel_mps2=2.0,
    max_angular_accel_radps2=15.0,
)
"""What the motors can do (the host's acceleration limits are tighter)."""


@dataclass(slots=True)
class SimKobukiSettings:
    """The simulated base's constants and initial state."""

    start_pose: Pose2D = field(default_factory=Pose2D)
    physics: DriverLimits = KOBUKI_PHYSICS
    noise: ActuatorNoise = field(default_factory=ActuatorNoise)
    gyro_noise_cdeg: float = 0.0
    """Std of the reported heading's noise, 0.01° units."""
    seed: int = 0
    start_timestamp_ms: int = 65_000
    """Near the 16-bit wrap so every run crosses it within a second."""
    start_encoder_ticks: tuple[int, int] = (65_400, 120)
    battery_v: float = 16.2
    hardware_version: tuple[int, int, int] = (1, 0, 4)
    firmware_version: tuple[int, int, int] = (1, 2, 0)
    unique_id: tuple[int, int, int] = (97713968, 842422349, 1361260615)
    period_s: float = PERIOD_S


@dataclass(frozen=True, slots=True)
class ReceivedCommand:
    arrival_s: float
    """``time.monotonic()`` when the packet was read."""
    command: p.Command


CommandHook = Callable[[ReceivedCommand], None]


class SimulatedKobuki:
    """A Kobuki at the end of a pty.  ``start()`` returns the device path; ``stop()`` ends it."""

    def __init__(self, settings: SimKobukiSettings | None = None) -> None:
        self.settings = s = settings or SimKobukiSettings()
        self.body = DiffDrive(s.physics, s.start_pose, s.noise, s.seed)
        self._rng_state = s.seed
        self._lock = threading.Lock()
        self._parser = p.PacketParser(validate=None)
        self._master = -1
        self._slave = -1
        self._wake_r, self._wake_w = -1, -1
        self._thread: threading.Thread | None = None
        self._running = False
        self._ticks = [float(s.start_encoder_ticks[0]), float(s.start_encoder_ticks[1])]
        self._timestamp_ms = float(s.start_timestamp_ms)
        self._bumper = self._cliff = self._wheel_drop = 0
        self._charger = p.Charger.DISCHARGING
        self._battery_v = s.battery_v
        self._silent = False
        self._corrupt = ""
        self._garbage = bytearray()
        self._extras = 0
        self._send_controller_info = False
        self._gains = p.SetControllerGain(0, 100_000, 100, 2_000)
        self._gyro_frame = 0
        self.commands: collections.deque[ReceivedCommand] = collections.deque(maxlen=4096)
        self.on_command: CommandHook | None = None
        self.packets_sent = 0
        self.device = ""
        self._symlink = ""

    # ------------------------------------------------------------------ lifecycle

    def start(self, symlink: str = "") -> str:
        """Open the pty, start streaming; returns the slave's path (optionally symlinked)."""
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no CR/LF mangling before the driver configures it
        os.set_blocking(self._master, False)
        self.device = os.ttyname(self._slave)
        if symlink:
            if os.path.lexists(symlink):
                os.unlink(symlink)
            os.symlink(self.device, symlink)
            self._symlink = symlink
        self._wake_r, self._wake_w = os.pipe()
        self._running = True
        self._thread = threading.Thread(target=self._run, name="kobuki-sim", daemon=True)
        self._thread.start()
        return symlink or self.device

    def stop(self) -> None:
        """Stop the thread and close the pty.  Idempotent."""
        if not self._running:
            return
        self._running = False
        os.write(self._wake_w, b"x")
        if self._thread is not None:
            self._thread.join(2.0)
        for fd in (self._master, self._slave, self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass
        if self._symlink and os.path.islink(self._symlink):
            os.unlink(self._symlink)

    def __enter__(self) -> SimulatedKobuki:
        self.start()
        return self

    def __exit__(self, *_: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ fault injection

    def set_bumper(self, bits: int) -> None:
        """0x01 right, 0x02 centre, 0x04 left."""
        with self._lock:
            self._bumper = bits & 0x07

    def set_cliff(self, bits: int) -> None:
        with self._lock:
            self._cliff = bits & 0x07

    def set_wheel_drop(self, bits: int) -> None:
        """0x01 right, 0x02 left."""
        with self._lock:
            self._wheel_drop = bits & 0x03

    def set_battery(self, voltage_v: float, charger: p.Charger = p.Charger.DISCHARGING) -> None:
        with self._lock:
            self._battery_v = voltage_v
            self._charger = charger

    def set_silent(self, silent: bool) -> None:
        """Stop (or resume) sending anything: a dead USB link as the host sees it."""
        with self._lock:
            self._silent = silent

    def set_corrupt(self, kind: str) -> None:
        """Keep streaming, but every packet broken: "checksum" (last byte flipped), "truncate"
        (the last third cut off), "noise" (the same number of bytes with no header); "" = healthy."""
        if kind not in CORRUPTIONS:
            raise ValueError(f"unknown corruption {kind!r} (known: {', '.join(sorted(CORRUPTIONS))})")
        with self._lock:
            self._corrupt = kind

    def inject(self, data: bytes) -> None:
        """Put raw bytes (garbage, a truncated packet) in the stream before the next packet."""
        with self._lock:
            self._garbage += data

    # ------------------------------------------------------------------ observation

    @property
    def pose(self) -> Pose2D:
        with self._lock:
            return self.body.pose

    def base_controls(self) -> list[ReceivedCommand]:
        """Every Base Control received so far (oldest first, at most 4096)."""
        with self._lock:
            return [c for c in self.commands if isinstance(c.command, p.BaseControl)]

    def feedback_packet(self) -> bytes:
        """The feedback packet the base would send now (tests and benchmarks build streams with it)."""
        with self._lock:
            return self._feedback_packet(self.body.pose)

    def advance(self, dt_s: float) -> bytes:
        """Step the simulation by ``dt_s`` without the thread; returns that step's packet."""
        with self._lock:
            self._advance(dt_s)
            return self._feedback_packet(self.body.pose)

    def last_base_control(self) -> p.BaseControl | None:
        controls = self.base_controls()
        command = controls[-1].command if controls else None
        return command if isinstance(command, p.BaseControl) else None

    # ------------------------------------------------------------------ the thread

    def _run(self) -> None:
        period = self.settings.period_s
        last = time.monotonic()
        next_tick = last + period
        while self._running:
            timeout = max(0.0, next_tick - time.monotonic())
            try:
                ready, _, _ = select.select([self._master, self._wake_r], [], [], timeout)
            except (OSError, ValueError):
                return
            if self._master in ready:
                self._read_commands()
            now = time.monotonic()
            if now >= next_tick:
                self._step(now - last)
                last = now
                next_tick += period
                if next_tick < now:
                    next_tick = now + period

    def _read_commands(self) -> None:
        try:
            data = os.read(self._master, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:  # EIO: no slave open right now
            time.sleep(0.001)
            return
        arrival = time.monotonic()
        for payload in self._parser.feed(data):
            commands, _ = p.decode_commands(payload)
            for command in commands:
                self._apply(ReceivedCommand(arrival, command))

    def _apply(self, received: ReceivedCommand) -> None:
        command = received.command
        with self._lock:
            self.commands.append(received)
            if isinstance(command, p.BaseControl):
                self.body.command_wheels(*p.speed_radius_to_wheels(command.speed_mm_s, command.radius_mm))
            elif isinstance(command, p.RequestExtraCommand):
                self._extras |= command.flags
            elif isinstance(command, p.GetControllerGain):
                self._send_controller_info = True
            elif isinstance(command, p.SetControllerGain):
                self._gains = command
        hook = self.on_command
        if hook is not None:
            hook(received)

    def _noise(self, std: float) -> float:
        if std <= 0.0:
            return 0.0
        # A tiny seeded LCG keeps the sim independent of numpy's global state.
        self._rng_state = (self._rng_state * 6364136223846793005 + 1442695040888963407) % (1 << 64)
        return std * ((self._rng_state >> 11) / float(1 << 53) * 2.0 - 1.0) * math.sqrt(3.0)

    def _advance(self, dt_s: float) -> None:
        self.body.step(dt_s)
        wheels = self.body.wheels
        self._ticks[0] += wheels.left_mps * dt_s * p.TICKS_PER_M
        self._ticks[1] += wheels.right_mps * dt_s * p.TICKS_PER_M
        self._timestamp_ms += dt_s * 1000.0

    def _step(self, dt_s: float) -> None:
        with self._lock:
            self._advance(dt_s)
            packet = self._feedback_packet(self.body.pose)
            if self._silent:
                self._garbage.clear()
                return
            data = bytes(self._garbage) + _corrupted(packet, self._corrupt)
            self._garbage.clear()
        try:
            os.write(self._master, data)
            self.packets_sent += 1
        except (BlockingIOError, OSError):
            pass  # nobody reading: the bytes are lost, as on a real unplugged cable

    def _feedback_packet(self, pose: Pose2D) -> bytes:
        s = self.settings
        _, omega = self.body.velocity()
        angle_cdeg = int(round(math.degrees(pose.theta_rad) * 100.0 + self._noise(s.gyro_noise_cdeg)))
        rate_cdeg = max(-32768, min(32767, int(round(math.degrees(omega) * 100.0))))
        gyro_digits = max(-32768, min(32767, int(round(math.degrees(omega) / p.GYRO_DEG_PER_DIGIT))))
        wheels = self.body.wheels
        pwm_l = max(-127, min(127, int(wheels.left_mps / 0.7 * 100)))
        pwm_r = max(-127, min(127, int(wheels.right_mps / 0.7 * 100)))
        basic = p.BasicSensorData(
            timestamp_ms=int(self._timestamp_ms) & 0xFFFF,
            bumper=self._bumper,
            wheel_drop=self._wheel_drop,
            cliff=self._cliff,
            left_encoder=int(round(self._ticks[0])) & 0xFFFF,
            right_encoder=int(round(self._ticks[1])) & 0xFFFF,
            left_pwm=pwm_l,
            right_pwm=pwm_r,
            buttons=0,
            charger=int(self._charger),
            battery_dv=max(0, min(255, int(round(self._battery_v * 10.0)))),
            overcurrent=0,
        )
        cliff_adc = tuple(200 if self._cliff & bit else 2000 for bit in (0x01, 0x02, 0x04))
        self._gyro_frame = (self._gyro_frame + 1) & 0xFF
        parts = [
            p.encode_basic(basic),
            p.encode_docking_ir(p.DockingIr(0, 0, 0)),
            p.encode_inertial(p.Inertial(max(-32768, min(32767, angle_cdeg)), rate_cdeg)),
            p.encode_cliff(p.CliffAdc(*cliff_adc)),
            p.encode_current(p.Current(min(255, abs(pwm_l)), min(255, abs(pwm_r)))),
            p.encode_raw_gyro(p.RawGyro(self._gyro_frame, ((0, 0, gyro_digits), (0, 0, gyro_digits)))),
            p.encode_gp_input(p.GpInput(0, (0, 0, 0, 0))),
        ]
        parts.extend(self._extra_parts())
        return p.frame(b"".join(parts))

    def _extra_parts(self) -> list[bytes]:
        s = self.settings
        parts: list[bytes] = []
        if self._extras & p.RequestExtra.HARDWARE_VERSION:
            parts.append(p.encode_version(p.Version("hardware", *s.hardware_version)))
        if self._extras & p.RequestExtra.FIRMWARE_VERSION:
            parts.append(p.encode_version(p.Version("firmware", *s.firmware_version)))
        if self._extras & p.RequestExtra.UNIQUE_ID:
            parts.append(p.encode_unique_id(p.UniqueId(*s.unique_id)))
        if self._send_controller_info:
            g = self._gains
            parts.append(p.encode_controller_info(p.ControllerInfo(g.gain_type, g.p, g.i, g.d)))
        self._extras = 0
        self._send_controller_info = False
        return parts


CORRUPTIONS = frozenset({"", "checksum", "truncate", "noise"})


def _corrupted(packet: bytes, kind: str) -> bytes:
    """``packet`` broken as :meth:`SimulatedKobuki.set_corrupt` describes."""
    if kind == "checksum":
        return packet[:-1] + bytes((packet[-1] ^ 0xFF,))
    if kind == "truncate":
        return packet[: 2 * len(packet) // 3]
    if kind == "noise":
        return bytes((0x55 + 7 * i) & 0xFF for i in range(len(packet))).replace(b"\xaa", b"\xab")
    return packet


def main(argv: list[str] | None = None) -> int:
    """``python -m qbotd.worldio.kobuki_pty``: serve a simulated Kobuki until Ctrl-C / SIGTERM."""
    parser = argparse.ArgumentParser(prog="python -m qbotd.worldio.kobuki_pty", description=__doc__.splitlines()[0])
    parser.add_argument("--link", default="", help="also create this symlink to the pty (e.g. /tmp/kobuki)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--log-commands", action="store_true",
        help="print each Base Control as 'command <monotonic_s> <speed_mm_s> <radius_mm>' on stdout",
    )
    args = parser.parse_args(argv)
    sim = SimulatedKobuki(SimKobukiSettings(seed=args.seed))
    if args.log_commands:
        def log(received: ReceivedCommand) -> None:
            command = received.command
            if isinstance(command, p.BaseControl):
                print(f"command {received.arrival_s:.9f} {command.speed_mm_s} {command.radius_mm}", flush=True)

        sim.on_command = log
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    device = sim.start(args.link)
    print(f"simulated Kobuki on {device} ({sim.device})", flush=True)
    try:
        done.wait()
    except KeyboardInterrupt:
        pass
    finally:
        sim.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
