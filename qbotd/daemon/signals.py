"""Robot signals: the mode on the Kobuki's LED1/LED2 and a sound sequence on mode changes.

In a room of five robots the LEDs say which one is searching, following or faulted.  Colours and
sounds per mode come from ``[signals]`` in robot.toml (live: ``qbotd param set
signals.modes.follow.led1=red`` shows within one blink period); a mode whose signal blinks
(``fault``, ``low_battery``) toggles both LEDs every ``blink_period_s``; ``muted`` silences the
sounds.  A base without the :class:`~qbotd.drivers.contracts.Signals` capability shows nothing,
and the fake base keeps what it was told, so status (``signals``) and the live view
(``/<id>/signals``) show the same on every driver.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import TYPE_CHECKING, Any

from qbotd.core.logsetup import get_logger
from qbotd.drivers.contracts import Signals
from qbotd.telemetry import sink as tm

if TYPE_CHECKING:
    from qbotd.daemon.parts import DaemonInternals

SIGNALS = "signals"
"""Telemetry topic suffix: led1, led2, sound, mode on every change."""


class RobotSignals:
    """The built-in component that drives the LEDs and the sounds (see the module docstring)."""

    name = "signals"

    def __init__(self) -> None:
        self._daemon: DaemonInternals | None = None
        self._out: Signals | None = None
        self._wake = asyncio.Event()
        self._sounds: list[str] = []
        self.leds = ("off", "off")
        self.last_sound = ""
        self.sounds_played = 0
        self.errors = 0
        self._phase_on = True
        self._log = get_logger("signals")

    async def start(self, daemon: DaemonInternals) -> None:
        self._daemon = daemon
        base = daemon.driver.base
        self._out = base if isinstance(base, Signals) else None
        self._log = get_logger("signals", robot_id=daemon.robot_id)
        daemon.on_mode.append(self._on_mode)
        daemon.status_sections["signals"] = self.status

    def _on_mode(self, mode: str, previous: str, cause: str) -> None:
        assert self._daemon is not None
        settings = self._daemon.config.signals
        sound = settings.for_mode(mode).sound
        if settings.enabled and not settings.muted and sound:
            self._sounds.append(sound)
        self._phase_on = True
        self._wake.set()

    async def run(self) -> None:
        assert self._daemon is not None
        daemon = self._daemon
        await self._show(daemon.mode)
        while True:
            settings = daemon.config.signals
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(settings.blink_period_s):
                    await self._wake.wait()
                    self._wake.clear()
                    await self._show(daemon.mode)
                    continue
            self._phase_on = not self._phase_on
            await self._show(daemon.mode)

    async def _show(self, mode: str) -> None:
        assert self._daemon is not None
        settings = self._daemon.config.signals
        signal = settings.for_mode(mode)
        leds = (signal.led1, signal.led2) if settings.enabled else ("off", "off")
        if signal.blink and not self._phase_on:
            leds = ("off", "off")
        sounds, self._sounds = self._sounds, []
        changed = leds != self.leds
        self.leds = leds
        out = self._out
        try:
            if out is not None and (changed or sounds):
                await out.set_leds(*leds)
            for sound in sounds:
                if out is not None:
                    await out.play_sound(sound)
                self.last_sound = sound
                self.sounds_played += 1
        except (OSError, ValueError) as exc:  # a signal is never worth stopping the robot for
            self.errors += 1
            self._log.warning("signal not shown", error=str(exc))
        if changed or sounds:
            now = asyncio.get_running_loop().time()
            self._daemon.sink.record(
                tm.topic(self._daemon.robot_id, SIGNALS),
                now,
                {"mode": mode, "led1": leds[0], "led2": leds[1], "sound": sounds[-1] if sounds else ""},
            )

    async def stop(self) -> None:
        if self._out is not None:
            with contextlib.suppress(Exception):
                await self._out.set_leds("off", "off")

    def status(self) -> dict[str, Any]:
        assert self._daemon is not None
        settings = self._daemon.config.signals
        return {
            "led1": self.leds[0],
            "led2": self.leds[1],
            "blinking": settings.enabled and settings.for_mode(self._daemon.mode).blink,
            "muted": settings.muted,
            "last_sound": self.last_sound,
            "sounds_played": self.sounds_played,
            "shown_on_base": self._out is not None,
        }
