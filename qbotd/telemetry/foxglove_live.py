"""Serve the telemetry live over the Foxglove WebSocket protocol.

foxglove-sdk 0.30 negotiates the subprotocol ``foxglove.sdk.v1`` (the successor of
``foxglove.websocket.v1``, same messages); current Foxglove app versions offer it.

The same channels as a recording (poses, transforms, JSON records, images, the 3D scene), via
foxglove-sdk's server on this sink's own context.  Bound to 127.0.0.1 by default: the robot's
telemetry is not published to the network unless ``--foxglove 0.0.0.0:8765`` says so.  The
server also broadcasts the run's clock (``Capability.Time``) so the app follows simulated time.
Per client, the SDK keeps a bounded backlog and drops the oldest data when a client is slow.

It also offers the robot's live parameters (``Capability.Parameters``): the app's Parameters panel
lists every ``robot.toml`` key, and a value edited there goes to the daemon exactly as
``qbotd param set`` does (validated like the file, refused keys and bad values left unchanged and
logged).  The SDK calls the listener on its own thread; the daemon's :class:`ParameterHost`
validates there and applies on the event loop.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import foxglove
from foxglove.websocket import Capability, Client, Parameter, ServerListener

from qbotd.core.errors import QbotdError
from qbotd.telemetry.bridge import ImageSettings, ThreadedFoxgloveSink
from qbotd.telemetry.convert import stamp_ns

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765


class LiveServerError(QbotdError):
    """The server could not start (address in use, bad host)."""


def parse_host_port(text: str | None) -> tuple[str, int]:
    """``HOST:PORT``, ``:PORT``, ``HOST`` or empty → (host, port); localhost and 8765 by default."""
    if not text:
        return DEFAULT_HOST, DEFAULT_PORT
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = text, str(DEFAULT_PORT)
    host = host.strip("[]") or DEFAULT_HOST
    try:
        port = int(port_text)
    except ValueError:
        raise LiveServerError(f"expected HOST:PORT, got {text!r}") from None
    if not 0 <= port <= 65535:
        raise LiveServerError(f"port must be 0–65535, got {port}")
    return host, port


class ParameterHost(Protocol):
    """The daemon side of the Parameters panel (called from the SDK's thread)."""

    def parameter_values(self) -> dict[str, Any]: ...

    def set_from_thread(self, pairs: Sequence[tuple[str, Any]], source: str) -> dict[str, Any]: ...


def _parameters(values: Mapping[str, Any], names: Sequence[str] = ()) -> list[Parameter]:
    wanted = names or list(values)
    return [Parameter(name, value=_native(values[name])) for name in wanted if name in values]


def _native(value: Any) -> Any:
    """Foxglove parameter values: integers travel as floats (the panel edits numbers as floats)."""
    if isinstance(value, bool) or not isinstance(value, (int, list, tuple)):
        return value
    if isinstance(value, (list, tuple)):
        return [_native(v) for v in value]
    return float(value)


class _ParameterListener(ServerListener):
    """``foxglove.websocket.ServerListener`` for the Parameters capability."""

    def __init__(self) -> None:
        self.host: ParameterHost | None = None
        self._lock = threading.Lock()

    def on_get_parameters(self, client: Client, param_names: list[str], request_id: str | None = None) -> list[Parameter]:
        host = self.host
        return _parameters(host.parameter_values(), param_names) if host is not None else []

    def on_set_parameters(self, client: Client, parameters: list[Parameter], request_id: str | None = None) -> list[Parameter]:
        host = self.host
        if host is None:
            return []
        pairs = [(p.name, p.get_value()) for p in parameters]
        with self._lock:
            values = host.set_from_thread(pairs, source=f"foxglove client {client.id}")
        return _parameters(values, [p.name for p in parameters])


class FoxgloveLive(ThreadedFoxgloveSink):
    """A ``TelemetrySink`` serving a live Foxglove WebSocket (port 0 = any free port)."""

    def __init__(
        self,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        *,
        name: str = "qbotd",
        images: ImageSettings = ImageSettings(rate_hz=5.0, format="jpeg", depth=False),
        encircle_radius_m: float | None = None,
    ) -> None:
        super().__init__(name=f"live-{port}", images=images, encircle_radius_m=encircle_radius_m)
        self._params = _ParameterListener()
        try:
            self.server: Any = foxglove.start_server(
                name=name,
                host=host,
                port=port,
                context=self.context,
                capabilities=[Capability.Time, Capability.Parameters],
                server_listener=self._params,
            )
        except Exception as exc:  # noqa: BLE001 - the SDK raises RuntimeError/OSError variants
            raise LiveServerError(f"cannot serve Foxglove on {host}:{port}: {exc}") from None
        self.host = host
        self._port = int(self.server.port)
        self._last_time_ns = -1
        self._start()

    def serve_parameters(self, host: ParameterHost) -> None:
        """Offer ``host``'s parameters to clients (the daemon calls this when it starts)."""
        self._params.host = host

    def publish_parameters(self, values: Mapping[str, Any]) -> None:
        """Tell subscribed clients that these parameters changed (from any source)."""
        try:
            self.server.publish_parameter_values(_parameters(values))
        except Exception:  # noqa: BLE001 - a sink never raises into the daemon
            self._count_error("parameter publish failed")

    @property
    def port(self) -> int:
        return self._port

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def _tick(self) -> None:
        now_ns = stamp_ns(self.latest_stamp_s)
        if now_ns != self._last_time_ns:
            self._last_time_ns = now_ns
            self.server.broadcast_time(now_ns)

    def _close_output(self) -> None:
        self.server.stop()
