"""The control socket: newline-delimited JSON over a Unix domain socket (mode 0600).

Protocol (one JSON object per line, UTF-8, each request answered by exactly one reply line)::

    → {"cmd": "status"}                                  ← {"ok": true, "result": {...}}
    → {"cmd": "mode", "mode": "follow"}                  ← {"ok": true, "result": {"mode": "follow", ...}}
    → {"cmd": "drive", "linear_mps": 0.1, "angular_radps": 0.0}
    → {"cmd": "ping"}                                    ← {"ok": true, "result": {"pong": true}}
    → anything malformed / unknown / too long            ← {"ok": false, "error": "…"}

An optional ``"id"`` in a request is echoed in its reply.  A request line may be at most
:data:`MAX_REQUEST_BYTES`; a longer one is answered with an error and the connection closed.  A
client that sends nothing for :data:`IDLE_TIMEOUT_S` is disconnected, replies that cannot be
written within :data:`WRITE_TIMEOUT_S` drop the client, and at most :data:`MAX_CLIENTS` connections
are held at once — so no client can block or exhaust the daemon.  The way in is never closed to
a new client, though (``qbotd mode stop`` must always get through): when all slots are taken, the
connection that has been waiting longest for its next request is closed to make room (it is told
why); only if every held client is in the middle of a request is the newcomer refused.  Commands
may be rate-limited (``rate_limits``: the daemon caps ``status``, whose reply is the expensive one,
so a status flood cannot load the loop); a request over its limit is answered at once with an
error, without running the handler.  Handlers run on the event loop and must be quick (they read
state and queue requests; they never wait for the robot).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import socket
import stat
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from qbotd.core.errors import QbotdError
from qbotd.core.jsonsafe import finite_json
from qbotd.core.logsetup import get_logger

MAX_REQUEST_BYTES = 4096
IDLE_TIMEOUT_S = 10.0
WRITE_TIMEOUT_S = 1.0
MAX_CLIENTS = 16

Handler = Callable[[Mapping[str, Any]], Mapping[str, Any]]
"""A command: takes the request object, returns the result object or raises :class:`RequestError`."""


class RequestError(QbotdError):
    """A request the daemon refuses; its message goes back to the client."""


class SocketInUseError(QbotdError):
    """Another live daemon already serves the socket path."""

    exit_code = 2


class SocketPathError(QbotdError):
    """The socket path cannot be used (too long for AF_UNIX, a file where a directory must be, …)."""

    exit_code = 2


def encode(obj: Mapping[str, Any]) -> bytes:
    """One reply line (NaN/inf become null so every JSON reader can parse it)."""
    return json.dumps(finite_json(obj), separators=(",", ":")).encode() + b"\n"


def dispatch(handlers: Mapping[str, Handler], line: bytes) -> dict[str, Any]:
    """Parse one request line and run its handler; every failure becomes an error reply."""
    try:
        request = json.loads(line)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        return {"ok": False, "error": f"malformed request: {exc}"}
    except RecursionError:  # 2000 nested brackets fit in a request line
        return {"ok": False, "error": "malformed request: nested too deeply"}
    if not isinstance(request, dict):
        return {"ok": False, "error": "malformed request: expected a JSON object"}
    reply: dict[str, Any] = {"id": request["id"]} if "id" in request else {}
    cmd = request.get("cmd")
    if not isinstance(cmd, str) or cmd not in handlers:
        known = ", ".join(sorted(handlers))
        return {**reply, "ok": False, "error": f"unknown command {cmd!r} (known: {known})"}
    try:
        result = handlers[cmd](request)
    except RequestError as exc:
        return {**reply, "ok": False, "error": str(exc)}
    return {**reply, "ok": True, "result": dict(result)}


def _command_of(line: bytes) -> object:
    try:
        request = json.loads(line)
    except (ValueError, RecursionError):
        return None
    return request.get("cmd") if isinstance(request, dict) else None


def _claim_path(path: Path) -> None:
    """Remove a stale socket file; refuse when a live daemon answers on it."""
    if not path.exists() and not path.is_symlink():
        return
    if not stat.S_ISSOCK(path.lstat().st_mode):
        raise SocketInUseError(f"{path} exists and is not a socket")
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    probe.settimeout(0.5)
    try:
        probe.connect(str(path))
    except PermissionError:
        # Someone else's socket (not ours to connect to, so not ours to remove: it may be live).
        raise SocketInUseError(f"{path} belongs to another user (permission denied)") from None
    except (ConnectionRefusedError, FileNotFoundError):
        path.unlink(missing_ok=True)
        return
    except OSError:
        path.unlink(missing_ok=True)
        return
    finally:
        probe.close()
    raise SocketInUseError(f"another qbotd is already serving {path}")


class RateLimit:
    """A token bucket: ``rate_per_s`` sustained, bursts of up to ``burst`` (default one second's)."""

    def __init__(self, rate_per_s: float, burst: float | None = None) -> None:
        self.rate_per_s = rate_per_s
        self.burst = burst if burst is not None else max(1.0, rate_per_s)
        self._tokens = self.burst
        self._at = -math.inf
        self.refused = 0

    def allow(self, now: float) -> bool:
        self._tokens = min(self.burst, self._tokens + (now - self._at) * self.rate_per_s) if self._at > -math.inf else self.burst
        self._at = now
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        self.refused += 1
        return False


class _Client:
    __slots__ = ("writer", "active_s", "busy")

    def __init__(self, writer: asyncio.StreamWriter, now: float) -> None:
        self.writer = writer
        self.active_s = now
        self.busy = False


class ControlServer:
    """Serves :data:`Handler` s on ``path`` until :meth:`close`."""

    def __init__(
        self, path: Path, handlers: Mapping[str, Handler], rate_limits: Mapping[str, float] | None = None
    ) -> None:
        self.path = path
        self.handlers = handlers
        self.rate_limits = {cmd: RateLimit(rate) for cmd, rate in (rate_limits or {}).items()}
        self._server: asyncio.AbstractServer | None = None
        self._clients: dict[asyncio.StreamWriter, _Client] = {}
        self.requests = 0
        self.errors = 0
        self.refused_clients = 0
        self.evicted_clients = 0
        self._bound = False
        self._log = get_logger("control_socket", path=str(path))

    async def start(self) -> None:
        """Bind the socket (0600).  Raises :class:`SocketInUseError` if a live daemon owns it,
        :class:`SocketPathError` (naming the path) if the path cannot hold a socket."""
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            _claim_path(self.path)
            self._server = await asyncio.start_unix_server(
                self._serve, path=str(self.path), limit=MAX_REQUEST_BYTES + 1
            )
        except OSError as exc:
            raise SocketPathError(f"control socket {self.path}: {exc.strerror or exc}") from None
        self._bound = True
        os.chmod(self.path, 0o600)

    async def serve_forever(self) -> None:
        """The socket's task: serve until cancelled."""
        assert self._server is not None, "start() first"
        await self._server.serve_forever()

    async def close(self) -> None:
        for writer in list(self._clients):
            writer.close()
        self._clients.clear()
        if self._server is not None:
            self._server.close()
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(self._server.wait_closed(), 0.2)
            self._server = None
        if self._bound:  # never remove a socket another daemon owns
            self._bound = False
            with contextlib.suppress(OSError):
                if stat.S_ISSOCK(self.path.lstat().st_mode):
                    self.path.unlink()

    async def _write(self, writer: asyncio.StreamWriter, reply: Mapping[str, Any]) -> None:
        writer.write(encode(reply))
        await asyncio.wait_for(writer.drain(), WRITE_TIMEOUT_S)

    def _make_room(self) -> bool:
        """Close the client idle the longest to make room for a new one; False if all are busy."""
        idle = [c for c in self._clients.values() if not c.busy]
        if not idle:
            return False
        oldest = min(idle, key=lambda c: c.active_s)
        self._clients.pop(oldest.writer, None)
        self.evicted_clients += 1
        with contextlib.suppress(Exception):
            oldest.writer.write(encode({"ok": False, "error": "closed: idle while the daemon was full (reconnect)"}))
        oldest.writer.close()
        return True

    def _limited(self, line: bytes, now: float) -> dict[str, Any] | None:
        """The refusal for a request over its command's rate limit, else ``None`` (cheap: no JSON
        parse unless the line names a limited command)."""
        for cmd, limit in self.rate_limits.items():
            if cmd.encode() in line and _command_of(line) == cmd and not limit.allow(now):
                return {"ok": False, "error": f"{cmd}: rate limit ({limit.rate_per_s:g} per second) exceeded; try again shortly"}
        return None

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        loop = asyncio.get_running_loop()
        if len(self._clients) >= MAX_CLIENTS and not self._make_room():
            self.refused_clients += 1
            with contextlib.suppress(Exception):
                await self._write(writer, {"ok": False, "error": "too many clients"})
            writer.close()
            return
        client = self._clients[writer] = _Client(writer, loop.time())
        try:
            while True:
                try:
                    line = await asyncio.wait_for(reader.readuntil(b"\n"), IDLE_TIMEOUT_S)
                except asyncio.LimitOverrunError:
                    self.errors += 1
                    await self._write(
                        writer, {"ok": False, "error": f"request too long (max {MAX_REQUEST_BYTES} bytes)"}
                    )
                    return
                except asyncio.IncompleteReadError as exc:
                    if exc.partial.strip():
                        self.errors += 1
                        await self._write(writer, {"ok": False, "error": "malformed request: no newline"})
                    return
                if not line.strip():
                    continue
                if writer not in self._clients:
                    return  # evicted while waiting
                client.busy = True
                self.requests += 1
                reply = self._limited(line, loop.time())
                if reply is None:
                    try:
                        reply = dispatch(self.handlers, line)
                    except Exception:
                        # A handler bug must not take the daemon down; report it and keep serving.
                        self._log.exception("control handler failed")
                        reply = {"ok": False, "error": "internal error (see the daemon's log)"}
                if not reply.get("ok"):
                    self.errors += 1
                await self._write(writer, reply)
                client.busy, client.active_s = False, loop.time()
        except (asyncio.TimeoutError, ConnectionError, BrokenPipeError):
            return
        finally:
            self._clients.pop(writer, None)
            writer.close()


class DaemonNotRunning(QbotdError):
    """No daemon answers on the socket."""


def request(path: Path, payload: Mapping[str, Any], timeout_s: float = 3.0) -> dict[str, Any]:
    """Client side (blocking, for the CLI): send one request, return the reply object.

    Every socket failure is a :class:`DaemonNotRunning` naming the path, never a bare
    ``OSError``: the CLI treats a ``BrokenPipeError`` as a closed stdout (exit 0), so one leaking
    from here would make a refused ``qbotd mode stop`` look like success.
    """
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.settimeout(timeout_s)
    try:
        try:
            sock.connect(str(path))
        except (FileNotFoundError, ConnectionRefusedError) as exc:
            raise DaemonNotRunning(f"no qbotd daemon is running on {path} ({exc.strerror})") from None
        except PermissionError:
            raise DaemonNotRunning(f"permission denied on {path} (run as the daemon's user)") from None
        except OSError as exc:  # e.g. a path too long for AF_UNIX, a file where a directory should be
            raise DaemonNotRunning(f"cannot connect to {path}: {exc.strerror or exc}") from None
        try:
            sock.sendall(json.dumps(payload).encode() + b"\n")
        except OSError:
            # The daemon closed at once (e.g. "too many clients"); the reply it wrote first, if
            # any, is still readable below.
            pass
        buf = b""
        while not buf.endswith(b"\n"):
            try:
                chunk = sock.recv(65536)
            except TimeoutError:
                raise DaemonNotRunning(f"the daemon on {path} did not answer within {timeout_s} s") from None
            except OSError as exc:
                raise DaemonNotRunning(f"the daemon on {path} closed the connection ({exc.strerror or exc})") from None
            if not chunk:
                raise DaemonNotRunning(f"the daemon on {path} closed the connection")
            buf += chunk
        try:
            reply = json.loads(buf)
        except (UnicodeDecodeError, json.JSONDecodeError):
            raise DaemonNotRunning(f"{path} did not answer like a qbotd daemon") from None
        if not isinstance(reply, dict):
            raise DaemonNotRunning(f"{path} did not answer like a qbotd daemon")
        return reply
    finally:
        sock.close()
