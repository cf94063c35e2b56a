"""Serve the telemetry live over the Foxglove WebSocket protocol.

foxglove-sdk 0.30 negotiates the subprotocol ``foxglove.sdk.v1`` (the successor of
``foxglove.websocket.v1``, same messages); current Foxglove app versions offer it.

The same channels as a recording (poses, transforms, JSON records, images, the 3D scene), via
foxglove-sdk's server on this sink's own context.  Bound to 127.0.0.1 by default: the robot's
telemetry is not published to the network unless ``--foxglove 0.0.0.0:8765`` says so.  The
server also broadcasts the run's clock (``Capability.Time``) so the app follows simulated time.
Per client, the SDK keeps a bounded backlog and drops the oldest data when a client is slow.
"""

from __future__ import annotations

from typing import Any

import foxglove
from foxglove.websocket import Capability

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
        try:
            self.server: Any = foxglove.start_server(
                name=name, host=host, port=port, context=self.context, capabilities=[Capability.Time]
            )
        except Exception as exc:  # noqa: BLE001 - the SDK raises RuntimeError/OSError variants
            raise LiveServerError(f"cannot serve Foxglove on {host}:{port}: {exc}") from None
        self.host = host
        self._port = int(self.server.port)
        self._last_time_ns = -1
        self._start()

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
