"""Client of a ``qbotd world`` server: one DEALER socket, request/reply with ids and a timeout.

Used by the fake driver in remote mode (``[fake] world_endpoint = "tcp://…"``), by lock-step
controllers (``step``) and by tests.  Requests are serialised by a lock; a reply whose ``id`` is not
the one awaited (left over from a timed-out or cancelled request) is discarded, so a late answer can
never be mistaken for the current one.
"""

from __future__ import annotations

import asyncio
import itertools

import msgspec
import zmq
import zmq.asyncio

from qbotd.core.errors import QbotdError
from qbotd.core.robot import DriverLimits
from qbotd.worldio import wire


class WorldLinkError(QbotdError, ConnectionError):
    """The world server did not answer in time, or answered with an error."""

    def __init__(self, message: str, code: str = "timeout") -> None:
        super().__init__(message)
        self.code = code


class WorldClient:
    """Talk to one world server.  ``connect`` before use, ``close`` when done (idempotent)."""

    def __init__(
        self,
        endpoint: str,
        timeout_s: float = 2.0,
        context: zmq.asyncio.Context | None = None,
    ) -> None:
        self.endpoint = endpoint
        self.timeout_s = timeout_s
        self._context = context
        self._socket: zmq.asyncio.Socket | None = None
        self._lock = asyncio.Lock()
        self._ids = itertools.count(1)
        self.world_t_s = 0.0
        self.lockstep = False

    def connect(self) -> None:
        if self._socket is not None:
            return
        context = self._context or zmq.asyncio.Context.instance()
        socket = context.socket(zmq.DEALER)
        socket.setsockopt(zmq.LINGER, 0)
        try:
            socket.connect(self.endpoint)
        except zmq.ZMQError as exc:
            socket.close(linger=0)
            raise WorldLinkError(f"world {self.endpoint}: cannot connect: {exc}", "connect") from None
        self._socket = socket

    def close(self) -> None:
        if self._socket is not None:
            self._socket.close(linger=0)
            self._socket = None

    async def request(self, message: wire.Request) -> wire.Reply:
        """Send ``message`` (its ``id`` is assigned here) and wait for the matching reply."""
        self.connect()
        socket = self._socket
        assert socket is not None
        rid = next(self._ids)
        message = msgspec.structs.replace(message, id=rid)
        async with self._lock:
            await socket.send(wire.encode(message))
            try:
                async with asyncio.timeout(self.timeout_s):
                    while True:
                        frames = await socket.recv_multipart()
                        try:
                            reply = wire.decode_reply(frames[-1])
                        except (msgspec.DecodeError, msgspec.ValidationError):
                            continue
                        if reply.id == rid:
                            break
            except TimeoutError:
                raise WorldLinkError(f"world {self.endpoint}: no reply within {self.timeout_s} s") from None
        if isinstance(reply, wire.Error):
            raise WorldLinkError(f"world {self.endpoint}: {reply.message}", reply.code)
        world_t = getattr(reply, "world_t_s", None)
        if isinstance(world_t, float):
            self.world_t_s = world_t
            self.lockstep = bool(getattr(reply, "lockstep", False))
        return reply

    async def hello(self, robot: str, limits: DriverLimits | None = None) -> wire.Welcome:
        reply = await self.request(wire.Hello(robot=robot, limits=limits))
        assert isinstance(reply, wire.Welcome)
        return reply

    async def command_wheels(self, robot: str, left_mps: float, right_mps: float) -> None:
        await self.request(wire.WheelCommand(robot=robot, left_mps=left_mps, right_mps=right_mps))

    async def command_velocity(self, robot: str, linear_mps: float, angular_radps: float) -> None:
        await self.request(wire.VelocityCommand(robot=robot, linear_mps=linear_mps, angular_radps=angular_radps))

    async def stop(self, robot: str) -> None:
        await self.request(wire.StopCommand(robot=robot))

    async def state(self, robot: str, scene: bool = False) -> wire.State:
        reply = await self.request(wire.GetState(robot=robot, scene=scene))
        assert isinstance(reply, wire.State)
        return reply

    async def step(self, dt_s: float) -> float:
        """Lock-step: advance the world by ``dt_s``; returns the new world time."""
        reply = await self.request(wire.Step(dt_s=dt_s))
        assert isinstance(reply, wire.Ok)
        return reply.world_t_s

    async def status(self) -> wire.Status:
        reply = await self.request(wire.GetStatus())
        assert isinstance(reply, wire.Status)
        return reply
