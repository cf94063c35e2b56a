"""Serve one :class:`~qbotd.world.world.World` to robots in other processes over ZeroMQ.

One ROUTER socket; each robot process connects a DEALER (:mod:`qbotd.worldio.client`) and sends wheel
commands and state requests (:mod:`qbotd.worldio.wire`).  Two time modes:

* **real time** — world time follows this process's monotonic clock (the event loop's), advanced
  before every request and every 20 ms, so robots in separate processes share one physical now;
* **lock-step** — world time moves only when a client sends ``Step(dt_s)``; a controller can run the
  world faster (or slower) than real time, and a robot sees exactly the world it commanded.

Bad requests get an ``Error`` reply and are counted in ``malformed``; nothing a client sends can
stop the server.  ``stop()`` closes the socket with linger 0.
"""

from __future__ import annotations

import asyncio
import math
from typing import Any

import msgspec
import zmq
import zmq.asyncio

from qbotd.core.logsetup import get_logger
from qbotd.world.world import World
from qbotd.worldio import wire

TICK_S = 0.02
"""Real-time mode: how often the world is advanced even without requests."""

log = get_logger("world.server")


class WorldServer:
    """A ZeroMQ ROUTER in front of one world; ``start`` binds, ``run`` serves, ``stop`` closes."""

    def __init__(
        self,
        world: World,
        bind: str = "tcp://127.0.0.1:5555",
        lockstep: bool = False,
        context: zmq.asyncio.Context | None = None,
        scenario_name: str = "",
    ) -> None:
        self.world = world
        self.bind = bind
        self.lockstep = lockstep
        self.scenario_name = scenario_name or world.scenario.name
        self.endpoint = ""
        self.requests = 0
        self.malformed = 0
        self._context = context
        self._socket: zmq.asyncio.Socket | None = None
        self._t0 = 0.0

    def now(self) -> float:
        """World time this server answers at (real time: loop clock since start)."""
        if self.lockstep:
            return self.world.time_s
        return asyncio.get_running_loop().time() - self._t0

    async def start(self) -> str:
        """Bind and return the actual endpoint (a ``:0`` port is resolved)."""
        context = self._context or zmq.asyncio.Context.instance()
        socket = context.socket(zmq.ROUTER)
        socket.setsockopt(zmq.LINGER, 0)
        socket.setsockopt(zmq.ROUTER_MANDATORY, 0)
        try:
            socket.bind(self.bind)
        except zmq.ZMQError as exc:
            socket.close(linger=0)
            raise OSError(f"cannot bind {self.bind}: {exc}") from None
        self._socket = socket
        last = socket.getsockopt(zmq.LAST_ENDPOINT)
        self.endpoint = last.decode() if isinstance(last, bytes) else str(last)
        self._t0 = asyncio.get_running_loop().time() - self.world.time_s
        log.info("world serving", endpoint=self.endpoint, lockstep=self.lockstep, scenario=self.scenario_name)
        return self.endpoint

    async def run(self, duration_s: float | None = None) -> None:
        """Serve until cancelled, or until world time reaches ``duration_s``."""
        if self._socket is None:
            await self.start()
        socket = self._socket
        assert socket is not None
        end = math.inf if duration_s is None else duration_s
        poller = zmq.asyncio.Poller()
        poller.register(socket, zmq.POLLIN)
        while self.now() < end:
            events = dict(await poller.poll(timeout=TICK_S * 1000))
            if not self.lockstep:
                self.world.advance_to(min(self.now(), end))
            if socket not in events:
                continue
            # Drain everything queued, without blocking.
            while True:
                try:
                    frames = await socket.recv_multipart(flags=zmq.NOBLOCK)
                except zmq.Again:
                    break
                await self._serve(socket, frames)

    async def _serve(self, socket: zmq.asyncio.Socket, frames: list[bytes]) -> None:
        self.requests += 1
        if len(frames) < 2:
            self.malformed += 1
            return
        envelope, payload = frames[:-1], frames[-1]
        reply = self.handle(payload)
        try:
            await socket.send_multipart([*envelope, wire.encode(reply)], flags=zmq.NOBLOCK)
        except zmq.ZMQError as exc:  # peer gone or its queue full: drop the reply
            log.warning("reply dropped", error=str(exc))

    def handle(self, payload: bytes) -> wire.Reply:
        """Answer one request payload (never raises)."""
        try:
            request = wire.decode_request(payload)
        except (msgspec.DecodeError, msgspec.ValidationError, RecursionError) as exc:
            self.malformed += 1
            version = wire.request_version(payload)
            rid = wire.request_id(payload)
            if version is not None and version != wire.PROTOCOL_VERSION:
                return wire.Error(id=rid, code="version", message=f"protocol v{version} not supported (server speaks v{wire.PROTOCOL_VERSION})")
            return wire.Error(id=rid, code="malformed", message=str(exc)[:200])
        if request.v != wire.PROTOCOL_VERSION:
            self.malformed += 1
            return wire.Error(id=request.id, code="version", message=f"protocol v{request.v} not supported (server speaks v{wire.PROTOCOL_VERSION})")
        try:
            return self._dispatch(request)
        except KeyError as exc:
            return wire.Error(id=request.id, code="unknown_robot", message=str(exc.args[0]) if exc.args else str(exc))
        except (ValueError, TypeError) as exc:
            self.malformed += 1
            return wire.Error(id=request.id, code="bad_request", message=str(exc)[:200])

    def _dispatch(self, request: wire.Request) -> wire.Reply:
        world = self.world
        if not self.lockstep:
            world.advance_to(self.now())
        rid = request.id
        if isinstance(request, wire.Hello):
            if request.limits is not None:
                # decoding validated every range (DriverLimits' constraints): usable physics
                world.set_limits(request.robot, request.limits)
            return wire.Welcome(
                id=rid,
                world_t_s=world.time_s,
                lockstep=self.lockstep,
                scenario=self.scenario_name,
                robots=world.robot_names,
                limits=world.limits(request.robot),
            )
        if isinstance(request, wire.WheelCommand):
            _finite(world, request.robot, request.left_mps, request.right_mps)
            world.command_wheels(request.robot, request.left_mps, request.right_mps)
        elif isinstance(request, wire.VelocityCommand):
            _finite(world, request.robot, request.linear_mps, request.angular_radps)
            world.command_velocity(request.robot, request.linear_mps, request.angular_radps)
        elif isinstance(request, wire.StopCommand):
            world.stop(request.robot)
        elif isinstance(request, wire.GetState):
            snap = world.snapshot(request.robot)
            return wire.State(
                id=rid,
                world_t_s=world.time_s,
                lockstep=self.lockstep,
                pose=snap.pose,
                odometry=snap.odometry,
                safety=snap.safety,
                battery=snap.battery,
                wheels_mps=(snap.wheel_left_mps, snap.wheel_right_mps),
                command_mps=(snap.command_left_mps, snap.command_right_mps),
                scene=world.scene(request.robot) if request.scene else None,
            )
        elif isinstance(request, wire.Step):
            if not self.lockstep:
                return wire.Error(id=rid, code="not_lockstep", message="step: the server runs in real time (start it with --lockstep)")
            if not (0.0 < request.dt_s <= wire.MAX_STEP_S):
                raise ValueError(f"step: dt_s must be in (0, {wire.MAX_STEP_S}], got {request.dt_s}")
            world.advance_by(request.dt_s)
        elif isinstance(request, wire.GetStatus):
            return wire.Status(
                id=rid,
                world_t_s=world.time_s,
                lockstep=self.lockstep,
                scenario=self.scenario_name,
                requests=self.requests,
                malformed=self.malformed,
                collisions=dict(world.counters),
                poses={name: world.pose(name) for name in world.robot_names},
            )
        return wire.Ok(id=rid, world_t_s=world.time_s, lockstep=self.lockstep)

    def stats(self) -> dict[str, Any]:
        return {
            "endpoint": self.endpoint,
            "lockstep": self.lockstep,
            "requests": self.requests,
            "malformed": self.malformed,
            **self.world.summary(),
        }

    async def stop(self) -> None:
        """Close the socket (linger 0).  Idempotent."""
        if self._socket is not None:
            self._socket.close(linger=0)
            self._socket = None


def _finite(world: World, robot: str, *values: float) -> None:
    """A non-finite command stops the robot first, then is reported as a bad request."""
    if not all(math.isfinite(v) for v in values):
        world.stop(robot)
        raise ValueError(f"command values must be finite, got {values}; {robot} stopped")
