"""The shared world over real ZeroMQ sockets: robustness, lock-step, and two real processes."""

from __future__ import annotations

import asyncio
import json
import math
import os
import signal
import subprocess
import sys
from collections.abc import AsyncIterator, Iterator
from pathlib import Path

import msgspec
import pytest
import zmq
import zmq.asyncio

from qbotd.config import load_robot_config
from qbotd.core.errors import ConfigError
from qbotd.core.robot import DriverLimits
from qbotd.drivers.fake.driver import FakeDriver
from qbotd.testing.checkout import REPO
from qbotd.world.world import World
from qbotd.worldio import wire
from qbotd.worldio.client import WorldClient, WorldLinkError
from qbotd.worldio.server import WorldServer

HERE = Path(__file__).resolve().parent


@pytest.fixture
async def lockstep_server() -> AsyncIterator[WorldServer]:
    server = WorldServer(World.from_file("demo"), "tcp://127.0.0.1:0", lockstep=True)
    await server.start()
    task = asyncio.create_task(server.run())
    yield server
    task.cancel()
    await asyncio.gather(task, return_exceptions=True)
    await server.stop()


async def test_malformed_requests_get_errors_and_are_counted(lockstep_server: WorldServer) -> None:
    sock = zmq.asyncio.Context.instance().socket(zmq.DEALER)
    sock.setsockopt(zmq.LINGER, 0)
    sock.connect(lockstep_server.endpoint)
    try:
        bad = [
            b"\xc1 not msgpack",
            msgspec.msgpack.encode({"op": "teleport", "v": 1, "id": 7}),
            msgspec.msgpack.encode({"op": "wheels", "v": 1, "id": 8, "robot": "qbot1", "left_mps": "fast", "right_mps": 0}),
            msgspec.msgpack.encode({"op": "status", "v": 99, "id": 9}),
            msgspec.msgpack.encode({"op": "wheels", "v": 1, "id": 10, "robot": "qbot1", "left_mps": float("nan"), "right_mps": 0.0}),
        ]
        codes = []
        for payload in bad:
            await sock.send(payload)
            reply = wire.decode_reply((await asyncio.wait_for(sock.recv_multipart(), 2.0))[-1])
            assert isinstance(reply, wire.Error)
            codes.append((reply.id, reply.code))
        assert codes == [(0, "malformed"), (7, "malformed"), (8, "malformed"), (9, "version"), (10, "bad_request")]
        assert lockstep_server.malformed == 5
        # Still serving.
        client = WorldClient(lockstep_server.endpoint)
        status = await client.status()
        assert status.malformed == 5 and status.scenario == "demo"
        with pytest.raises(WorldLinkError, match="robot 'ghost' is not in scenario demo") as info:
            await client.hello("ghost")
        assert info.value.code == "unknown_robot"
        client.close()
    finally:
        sock.close(linger=0)


async def test_lockstep_advances_only_when_stepped(lockstep_server: WorldServer) -> None:
    client = WorldClient(lockstep_server.endpoint)
    welcome = await client.hello("qbot1")
    assert welcome.lockstep and welcome.world_t_s == 0.0
    await client.command_velocity("qbot1", 0.3, 0.0)
    await asyncio.sleep(0.3)  # real time passes; the world does not
    state = await client.state("qbot1")
    assert state.world_t_s == 0.0 and state.pose.x_m == -1.5
    t = 0.0
    for _ in range(10):  # 10 s of world time in a few milliseconds, re-commanding each 0.1 s
        await client.command_velocity("qbot1", 0.3, 0.0)
        t = await client.step(0.1)
    assert t == pytest.approx(1.0)
    state = await client.state("qbot1")
    assert state.world_t_s == pytest.approx(1.0)
    assert state.pose.x_m == pytest.approx(-1.5 + 0.3 * 1.0 - 0.3 * 0.3 / (2 * 0.5), abs=0.01)
    with pytest.raises(WorldLinkError, match="dt_s must be in"):
        await client.step(-1.0)
    client.close()


async def test_remote_fake_driver_in_lockstep(lockstep_server: WorldServer) -> None:
    config = load_robot_config(None, [("robot.id", "qbot3"), ("fake.world_endpoint", lockstep_server.endpoint)])
    driver = FakeDriver(config)
    assert driver.remote and driver.world is None
    await driver.start()
    controller = WorldClient(lockstep_server.endpoint)
    for _ in range(20):
        await driver.base.set_velocity(0.2, 0.0)
        await controller.step(0.05)
    odom = await driver.base.read_odometry()
    assert odom.stamp_s == pytest.approx(1.0) and driver.clock() == pytest.approx(1.0)
    assert odom.pose.y_m > -1.8 + 0.1  # qbot3 faces +y
    await driver.close()
    await driver.close()
    assert lockstep_server.world.snapshot("qbot3").wheel_left_mps == 0.0
    controller.close()
    bad = load_robot_config(None, [("robot.id", "qbot7"), ("fake.world_endpoint", lockstep_server.endpoint)])
    with pytest.raises(ConfigError, match="qbot7"):
        await FakeDriver(bad).start()


@pytest.fixture
def world_process() -> Iterator[tuple[subprocess.Popen[str], str]]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "qbotd", "world", "--scenario", "demo", "--bind", "tcp://127.0.0.1:0", "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()
    info = json.loads(line)
    assert info["event"] == "serving" and info["robots"] == ["qbot1", "qbot2", "qbot3"]
    yield proc, info["endpoint"]
    if proc.poll() is None:
        proc.kill()
        proc.wait()


async def test_world_shared_by_two_processes_shows_each_robot_to_the_other(
    world_process: tuple[subprocess.Popen[str], str],
) -> None:
    proc, endpoint = world_process
    # Robot B: qbot2 in its own process, drives 1.0 s at 0.3 m/s (it faces -x).
    robot_b = await asyncio.create_subprocess_exec(
        sys.executable, str(HERE / "remote_robot.py"), endpoint, "qbot2", "0.3", "1.0",
        stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE, cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    # Robot A: qbot1 in this process, drives forward meanwhile.
    config = load_robot_config(None, [("robot.id", "qbot1"), ("fake.world_endpoint", endpoint), ("camera.kind", "none")])
    robot_a = FakeDriver(config)
    await robot_a.start()
    assert robot_b.stdout is not None and robot_b.stdin is not None
    report_task = asyncio.create_task(robot_b.stdout.readline())
    while not report_task.done():
        await robot_a.base.set_velocity(0.2, 0.0)
        await asyncio.wait({report_task}, timeout=0.05)
    await robot_a.base.stop()
    first = json.loads(await report_task)
    observer = WorldClient(endpoint)
    status = await observer.status()
    pose_b, pose_a = status.poses["qbot2"], status.poses["qbot1"]
    assert pose_b.x_m < 1.5 - 0.15  # B really moved
    assert pose_a.x_m > -1.5 + 0.1  # A really moved
    # A's scene contains B's cylinder at B's moved pose.
    seen_by_a = (await observer.state("qbot1", scene=True)).scene
    assert seen_by_a is not None
    cyl = {c.name: c for c in seen_by_a.cylinders}
    assert "qbot1" not in cyl
    assert (cyl["qbot2"].x_m, cyl["qbot2"].y_m) == pytest.approx((pose_b.x_m, pose_b.y_m), abs=1e-9)
    # B's scene (asked in B's process, after A stopped) contains A at A's moved pose.
    robot_b.stdin.write(b"see\n")
    await robot_b.stdin.drain()
    second = json.loads(await asyncio.wait_for(robot_b.stdout.readline(), 10.0))
    assert "qbot2" not in second["seen"]
    assert second["seen"]["qbot1"] == pytest.approx([pose_a.x_m, pose_a.y_m], abs=1e-9)
    assert first["odometry"]["x_m"] < 1.5 - 0.15
    robot_b.stdin.close()
    assert await asyncio.wait_for(robot_b.wait(), 10.0) == 0
    await robot_a.close()
    observer.close()
    # SIGTERM: clean exit 0 with a final JSON summary.
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["event"] == "stopped" and summary["malformed"] == 0 and summary["requests"] > 20


def test_world_cli_duration_exits_by_itself() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "qbotd", "world", "--scenario", "chamber", "--bind", "tcp://127.0.0.1:0", "--duration", "0.3", "--json"],
        capture_output=True, text=True, timeout=30, cwd=REPO,
    )
    assert result.returncode == 0, result.stderr
    lines = [json.loads(line) for line in result.stdout.splitlines()]
    assert [line["event"] for line in lines] == ["serving", "stopped"]
    assert lines[1]["t_s"] == pytest.approx(0.3, abs=0.03)
    assert set(lines[1]["robots"]) == {"qbot1", "qbot2"}


def test_world_cli_bind_failure_is_one_line() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "qbotd", "world", "--bind", "nonsense://x"],
        capture_output=True, text=True, timeout=30, cwd=REPO,
    )
    assert result.returncode == 1
    assert result.stderr.strip().startswith("qbotd: error: world: cannot bind nonsense://x")
    assert len(result.stderr.strip().splitlines()) == 1


async def test_remote_camera_waits_for_lockstep_ticks(lockstep_server: WorldServer) -> None:
    config = load_robot_config(None, [("robot.id", "qbot1"), ("fake.world_endpoint", lockstep_server.endpoint), ("camera.rate_hz", 10.0)])
    driver = FakeDriver(config)
    await driver.start()
    assert driver.camera is not None
    controller = WorldClient(lockstep_server.endpoint)
    frame_task = asyncio.create_task(driver.camera.read_frame())
    await asyncio.sleep(0.2)
    assert not frame_task.done()  # world time stands still: no tick, no frame
    while not frame_task.done():
        await controller.step(0.025)
        await asyncio.sleep(0.01)
    frame = frame_task.result()
    assert frame.stamp_s == pytest.approx(0.1, abs=0.026) and frame.seq == 1
    yellow = (frame.rgb[..., 0] >= 150) & (frame.rgb[..., 1] >= 120) & (frame.rgb[..., 2] <= 90)
    assert yellow.sum() > 100  # rendered locally from the served scene: the ball ahead of qbot1
    await driver.base.set_velocity(0.3, 0.0)
    await controller.step(0.1)
    state = await controller.state("qbot1")
    assert state.command_mps[0] == pytest.approx(0.3) and 0.0 < state.wheels_mps[0] <= 0.3
    controller.close()
    await driver.close()


DEEP = b"\x91" * 3000 + b"\xc0"


def test_deeply_nested_request_gets_an_error_reply() -> None:
    server = WorldServer(World.from_file("demo"), "tcp://127.0.0.1:0", lockstep=True)
    reply = server.handle(b"\x81\xa1v" + DEEP)
    assert isinstance(reply, wire.Error) and reply.code == "malformed"
    assert server.malformed == 1


@pytest.mark.parametrize("field", ["wheel_base_m", "max_wheel_speed_mps", "command_timeout_s"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_hello_with_unusable_limits_is_refused_and_the_world_keeps_running(field: str, value: float) -> None:
    """Zero, negative or non-finite limits reached the physics (a division by the wheel base
    or the top speed raised ZeroDivisionError out of the server on the next step).  Decoding
    the hello validates DriverLimits' ranges, so the reply names the offending key."""
    server = WorldServer(World.from_file("demo"), "tcp://127.0.0.1:0", lockstep=True)
    limits = msgspec.structs.replace(DriverLimits(), **{field: value})
    reply = server.handle(wire.encode(wire.Hello(robot="qbot1", limits=limits)))
    assert isinstance(reply, wire.Error) and reply.code == "malformed"
    assert f"limits.{field}" in reply.message
    assert server.malformed == 1
    assert isinstance(server.handle(wire.encode(wire.VelocityCommand(robot="qbot1", linear_mps=0.3, angular_radps=0.5))), wire.Ok)
    assert isinstance(server.handle(wire.encode(wire.Step(dt_s=1.0))), wire.Ok)
    pose = server.world.pose("qbot1")
    assert math.isfinite(pose.x_m) and math.isfinite(pose.theta_rad) and pose.theta_rad != 0.0
