"""The production Kobuki base against the simulated Kobuki over a real pseudo-terminal."""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import AsyncIterator, Callable

import msgspec
import pytest

from qbotd.codecs import kobuki as p
from qbotd.core.robot import DriverLimits, SafetyState
from qbotd.drivers.contracts import Base
from qbotd.drivers.qbot2.base import KobukiBase, KobukiUnavailable
from qbotd.drivers.qbot2.transport import LinkStatus, SerialLink
from qbotd.worldio.kobuki_pty import SimulatedKobuki

LIMITS = DriverLimits(wheel_base_m=0.23)


async def wait_until(predicate: Callable[[], bool], timeout_s: float = 3.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError("condition not reached in time")
        await asyncio.sleep(0.01)


async def hold(base: KobukiBase, v: float, w: float, seconds: float) -> None:
    """Command (v, ω) at 50 Hz like the daemon's control loop."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        await base.set_velocity(v, w)
        await asyncio.sleep(0.02)


@pytest.fixture
async def base(sim: SimulatedKobuki) -> AsyncIterator[KobukiBase]:
    b = KobukiBase(sim.device, LIMITS)
    await b.start()
    yield b
    await b.close()


async def test_it_is_a_base_and_reports_identity(base: KobukiBase) -> None:
    assert isinstance(base, Base)
    await wait_until(lambda: base.info()["unique_id"] != "")
    info = base.info()
    assert info["link"] == "up"
    assert info["hardware_version"] == "1.0.4"
    assert info["firmware_version"] == "1.2.0"
    assert info["unique_id"] == "97713968-842422349-1361260615"
    battery = await base.read_battery()
    assert battery.voltage_v == pytest.approx(16.2)
    assert battery.charger == "discharging"


async def test_odometry_tracks_the_true_pose(base: KobukiBase, sim: SimulatedKobuki) -> None:
    await hold(base, 0.3, 0.6, 1.2)
    await hold(base, 0.0, 0.0, 0.4)
    odom = await base.read_odometry()
    truth = sim.pose
    travelled = math.hypot(truth.x_m, truth.y_m)
    assert travelled > 0.3
    assert odom.pose.distance_to(truth) < 0.01 + 0.01 * travelled
    assert abs(odom.pose.theta_rad - truth.theta_rad) < math.radians(1.0)
    assert odom.frame_id == "world"
    assert abs(odom.stamp_s - asyncio.get_running_loop().time()) < 0.1


async def test_commands_are_resent_after_every_feedback(base: KobukiBase, sim: SimulatedKobuki) -> None:
    await base.set_velocity(0.1, 0.0)
    await asyncio.sleep(0.05)
    before, sent_before = len(sim.base_controls()), sim.packets_sent
    await asyncio.sleep(0.6)  # no new command from us (the watchdog zeroes it; still re-sent)
    resent = len(sim.base_controls()) - before
    feedback = sim.packets_sent - sent_before
    assert feedback >= 20
    assert abs(resent - feedback) <= 3  # one Base Control per feedback packet, ± in-flight ones


async def test_acceleration_is_limited(base: KobukiBase, sim: SimulatedKobuki) -> None:
    start = len(sim.base_controls())
    await hold(base, 0.5, 0.0, 1.3)  # 0.5 m/s at 0.5 m/s²: a one-second ramp
    received = [c for c in sim.base_controls()[start:] if isinstance(c.command, p.BaseControl)]
    speeds = [c.command.speed_mm_s for c in received if isinstance(c.command, p.BaseControl)]
    assert speeds[0] <= 60  # first step from rest: at most a·dt plus one feedback gap
    steps = [b - a for a, b in zip(speeds, speeds[1:])]
    assert max(steps) <= 0.5 * 1000 * 0.1 + 1  # never more than a·(max gap 0.1 s)
    half = next(c.arrival_s for c, s in zip(received, speeds) if s >= 250)
    assert half - received[0].arrival_s == pytest.approx(0.5, abs=0.1)
    assert speeds[-1] == 500
    await base.stop()
    await wait_until(lambda: sim.last_base_control() == p.BaseControl(0, 0), 0.5)  # stop() is not ramped


async def test_watchdog_stops_the_base_when_commands_stop(base: KobukiBase, sim: SimulatedKobuki) -> None:
    await hold(base, 0.3, 0.0, 1.0)
    assert sim.last_base_control() == p.BaseControl(300, 0)
    await asyncio.sleep(LIMITS.command_timeout_s)
    await wait_until(lambda: sim.last_base_control() == p.BaseControl(0, 0), 1.0)
    assert base.info()["watchdog_stops"] == 1
    await asyncio.sleep(0.3)
    assert abs(sim.body.velocity()[0]) < 1e-9


async def test_bumper_stops_at_once_and_calls_listeners(base: KobukiBase, sim: SimulatedKobuki) -> None:
    events: list[SafetyState] = []
    base.add_safety_listener(events.append)
    base.add_safety_listener(lambda _: 1 / 0)  # a broken listener must not break the link
    await hold(base, 0.3, 0.0, 0.8)
    sim.set_bumper(0x02)
    await wait_until(lambda: bool(events))
    assert events[0].bumper_center and events[0].active() == ["bumper_center"]
    await wait_until(lambda: sim.last_base_control() == p.BaseControl(0, 0), 0.5)
    assert (await base.read_safety()).triggered
    assert base.info()["safety_stops"] == 1
    sim.set_bumper(0)
    await wait_until(lambda: len(events) >= 2)
    assert not events[-1].triggered
    assert base.info()["link"] == "up"


async def test_cliff_and_wheel_drop_are_reported(base: KobukiBase, sim: SimulatedKobuki) -> None:
    sim.set_cliff(0x04)
    sim.set_wheel_drop(0x01)
    await wait_until(lambda: base._safety.triggered)
    await asyncio.sleep(0.05)
    assert set((await base.read_safety()).active()) == {"cliff_left", "wheel_drop_right"}


async def test_link_loss_stops_and_reconnects(base: KobukiBase, sim: SimulatedKobuki) -> None:
    await hold(base, 0.3, 0.0, 0.5)
    statuses: list[str] = []
    sim.set_silent(True)
    await wait_until(lambda: base.link_status is LinkStatus.LOST, 1.0)
    statuses.append(str(base.info()["link"]))
    # the host still commands during the outage; the base keeps the stop it was sent
    await hold(base, 0.3, 0.0, 0.3)
    assert sim.last_base_control() == p.BaseControl(0, 0)
    sim.set_silent(False)
    await wait_until(lambda: base.link_status is LinkStatus.UP, 3.0)
    info = base.info()
    assert statuses == ["lost"]
    assert info["link_losses"] == 1 and int(str(info["connects"])) >= 2
    await hold(base, 0.2, 0.0, 0.5)
    assert sim.last_base_control() == p.BaseControl(200, 0)


async def test_garbage_and_truncated_packets_do_not_disturb_the_link(base: KobukiBase, sim: SimulatedKobuki) -> None:
    before = base.info()["feedback_packets"]
    assert isinstance(before, int)
    good = sim.feedback_packet()
    for k in range(20):
        sim.inject(bytes(range(k, 256, 7)) + b"\xaa\x55\x30" + good[: 10 + k])
        await asyncio.sleep(0.02)
    await asyncio.sleep(0.2)
    info = base.info()
    assert info["link"] == "up"
    assert int(str(info["feedback_packets"])) - before >= 15
    assert int(str(info["checksum_errors"])) > 0


async def test_battery_and_charger_follow_the_base(base: KobukiBase, sim: SimulatedKobuki) -> None:
    sim.set_battery(14.0, p.Charger.DOCK_CHARGING)
    await wait_until(lambda: base._battery is not None and base._battery.voltage_v == pytest.approx(14.0))
    battery = await base.read_battery()
    assert battery.charging and battery.charger == "dock_charging"
    assert battery.percent == pytest.approx(95 * 0.8 / 3.3 + 5)


async def test_close_sends_a_stop(sim: SimulatedKobuki) -> None:
    b = KobukiBase(sim.device, LIMITS)
    await b.start()
    await hold(b, 0.3, 0.0, 0.5)
    await b.close()
    await b.close()
    await wait_until(lambda: sim.last_base_control() == p.BaseControl(0, 0), 1.0)


async def test_saturation_keeps_curvature(base: KobukiBase, sim: SimulatedKobuki) -> None:
    fast = msgspec.structs.replace(LIMITS, max_linear_accel_mps2=50.0, max_angular_accel_radps2=500.0)
    base._limits = fast
    await hold(base, 1.0, 2.0, 0.3)  # wheels would be 1.23 / 0.77 m/s: scaled by 0.7/1.23
    command = sim.last_base_control()
    assert command is not None
    v, w = base._command
    assert v / w == pytest.approx(0.5, rel=1e-6)
    assert v + w * 0.115 == pytest.approx(0.7, rel=1e-6)


async def test_missing_device_is_a_clear_error() -> None:
    b = KobukiBase("/dev/does-not-exist-kobuki", LIMITS, startup_timeout_s=0.3)
    with pytest.raises(KobukiUnavailable, match="does-not-exist-kobuki"):
        await b.start()


async def test_wheel_speeds_and_raw_commands_reach_the_base(base: KobukiBase, sim: SimulatedKobuki) -> None:
    for _ in range(60):
        await base.set_wheel_speeds(0.1, 0.2)  # v = 0.15, ω = 0.1/0.23
        await asyncio.sleep(0.02)
    assert sim.last_base_control() == p.BaseControl(*p.velocity_to_speed_radius(0.15, 0.1 / 0.23, 0.23))
    assert base.send(p.sound_sequence(p.SoundSequence.BUTTON), p.gp_output(p.GpOutput.LED1_GREEN))
    await wait_until(lambda: any(isinstance(c.command, p.GpOutputCommand) for c in sim.commands))
    kinds = {type(c.command) for c in sim.commands}
    assert p.SoundSequenceCommand in kinds and p.RequestExtraCommand in kinds


async def test_an_unexpected_failure_does_not_end_the_serial_supervisor(sim: SimulatedKobuki) -> None:
    """A bug below or beside the supervisor (here: opening the port raises what no serial stack
    documents) is logged and survived; ended silently, the link would stay down with nobody
    retrying."""
    statuses: list[LinkStatus] = []
    parser = p.PacketParser()

    def on_data(data: bytes, arrival_s: float) -> None:
        for _ in parser.feed(data):
            link.packet_received(arrival_s)

    link = SerialLink(sim.device, on_data, statuses.append, backoff_max_s=0.2)
    real_open = link._open
    calls = 0

    async def flaky_open() -> None:
        nonlocal calls
        calls += 1
        if calls == 1:
            raise RuntimeError("serial stack bug")
        await real_open()

    link._open = flaky_open  # type: ignore[method-assign]
    await link.start()
    try:
        assert await link.wait_up(5.0)
        assert calls == 2 and link.supervisor_errors == 1
        assert link.extra()["supervisor_errors"] == 1 and link.status is LinkStatus.UP
    finally:
        await link.close()
