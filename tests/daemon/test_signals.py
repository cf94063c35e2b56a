"""Robot signals: the mode on LED1/LED2 and a sound on changes — bytes on the pty Kobuki, state in
the fake driver's status; colours live-configurable, mutable, a fault blinks."""

from __future__ import annotations

import asyncio
import shutil
import tempfile
import time
from pathlib import Path

import pytest

from qbotd.codecs import kobuki as p
from qbotd.testing.checkout import REPO
from qbotd.testing.daemon import robot_config, start_daemon
from qbotd.testing.process import DaemonProcess
from qbotd.worldio.kobuki_pty import SimulatedKobuki

RAILS = 0x00F0


def _gp_outputs(sim: SimulatedKobuki) -> list[int]:
    return [c.command.flags for c in list(sim.commands) if isinstance(c.command, p.GpOutputCommand)]


def _sounds(sim: SimulatedKobuki) -> list[int]:
    return [c.command.sequence for c in list(sim.commands) if isinstance(c.command, p.SoundSequenceCommand)]


def _until(what: object, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not what():  # type: ignore[operator]
        assert time.monotonic() < deadline, "not reached"
        time.sleep(0.02)


def test_led_and_sound_bytes_match_the_protocol() -> None:
    assert p.frame(p.led_output("green", "off")) == bytes.fromhex("aa55040c02f002f8")
    assert p.led_output("orange", "red") == bytes([12, 2, 0xF0, 0x07])
    assert p.frame(p.sound_sequence_named("on")) == bytes.fromhex("aa550304010006")  # the reference fixture
    with pytest.raises(ValueError, match="LED colour must be one of off, red, green, orange, got 'blue'"):
        p.led_output("blue", "off")


def test_the_daemon_shows_its_mode_on_the_pty_kobuki() -> None:
    """A real ``qbotd run --driver qbot2`` process: each mode's LEDs arrive as General Purpose Output
    packets that keep the power rails on; manual plays the button sequence; mute silences it."""
    sim = SimulatedKobuki()
    sim.start()
    tmp = Path(tempfile.mkdtemp(prefix="qbot-signals-"))
    d = DaemonProcess(tmp, sim.device, "none", robot_id="qbot8")
    try:
        d.wait(lambda s: s["ready"], 15.0)
        _until(lambda: RAILS | 0x0200 in _gp_outputs(sim))  # stopped: LED1 green, LED2 off
        assert d.status()["signals"]["led1"] == "green"
        assert d.request("mode", mode="manual")["ok"]
        _until(lambda: RAILS | 0x0300 in _gp_outputs(sim))  # manual: LED1 orange
        _until(lambda: int(p.SoundSequence.BUTTON) in _sounds(sim))
        assert all(flags & RAILS == RAILS for flags in _gp_outputs(sim))
        # colours and sound are live parameters
        reply = d.request("param", op="set", set=["signals.modes.stopped.led2=red", "signals.muted=true"])
        assert reply["ok"], reply
        sounds_before = len(_sounds(sim))
        assert d.request("mode", mode="stop")["ok"]
        _until(lambda: RAILS | 0x0200 | 0x0400 in _gp_outputs(sim))  # stopped now: LED1 green, LED2 red
        assert d.request("mode", mode="manual")["ok"]
        _until(lambda: d.status()["mode"] == "manual")
        time.sleep(0.3)
        assert len(_sounds(sim)) == sounds_before  # muted
    finally:
        d.stop()
        sim.stop()
        shutil.rmtree(tmp, ignore_errors=True)


@pytest.mark.looptime
async def test_fake_driver_shows_the_signals_in_status_and_a_fault_blinks() -> None:
    h = await start_daemon(robot_config(REPO / "config" / "scenarios" / "single.toml", ("modes.initial_mode", "stopped")))
    try:
        await h.wait_mode("stopped", 10.0)
        await h.wait_for(lambda: h.driver.base.leds == ("green", "off"), 2.0)
        h.daemon.request_mode("detect")
        await h.wait_for(lambda: h.driver.base.leds == ("green", "orange"), 2.0)
        assert h.daemon.status()["signals"]["led2"] == "orange"
        assert h.daemon.machine is not None
        h.daemon.machine.request("fault", "fault: test")
        await h.wait_mode("fault", 2.0)
        seen: set[tuple[str, str]] = set()
        for _ in range(30):
            seen.add(h.driver.base.leds)
            await asyncio.sleep(0.1)
        assert seen == {("red", "red"), ("off", "off")}  # blinking
        assert "error" in h.driver.base.sounds
        assert h.daemon.status()["signals"]["blinking"] is True
    finally:
        await h.stop()
