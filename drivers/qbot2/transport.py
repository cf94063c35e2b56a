"""The Kobuki's USB serial link on asyncio: open, read, write, notice silence, reconnect.

pyserial-asyncio-fast does the I/O: the port is opened and closed in the default executor (both
can block on USB), reads and writes are non-blocking on the event loop's reader/writer callbacks.
115200 8N1, no flow control, opened exclusively (a second daemon on the same port fails instead of
interleaving commands).

The link is *up* while valid packets keep arriving — bytes alone prove nothing: noise, a
wrong baud rate or a stream of packets with bad checksums is a link that tells us nothing about
the bumpers.  The owner decodes the stream and calls :meth:`SerialLink.packet_received` for every
packet whose checksum verified.  The Kobuki streams feedback every 20 ms, so no valid packet for
``link_timeout_s`` (0.1 s) means the link is lost: the owner is told first (so it can still try to
send a stop), then the port is closed and reopened with exponential backoff
(``backoff_initial_s`` doubling to ``backoff_max_s``; reset once a connection delivers a valid
packet).  Loss reports are rate-limited (the first, then one summary per
:data:`LOSS_LOG_PERIOD_S`) so a flapping cable cannot flood the journal.
"""

from __future__ import annotations

import asyncio
import contextlib
import enum
import glob
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import serial
import serial_asyncio_fast

from qbotd.core.logsetup import get_logger

DEFAULT_DEVICE = "/dev/kobuki"
LOSS_LOG_PERIOD_S = 5.0
"""At most one ``serial_link_lost`` warning per this period (the others are counted in it)."""


class LinkStatus(enum.Enum):
    CONNECTING = "connecting"
    UP = "up"
    LOST = "lost"
    CLOSED = "closed"


@dataclass(slots=True)
class LinkInfo:
    """What status reports about the link."""

    status: LinkStatus = LinkStatus.CONNECTING
    device: str = ""
    connects: int = 0
    losses: int = 0
    last_error: str = ""
    bytes_received: int = 0
    """Bytes read in the current connection (valid or not)."""
    packets: int = 0
    """Valid packets in the current connection."""


def resolve_device(configured: str) -> str:
    """The configured device, else ``/dev/kobuki``, else the first ``/dev/ttyUSB*``."""
    if configured:
        return configured
    if os.path.exists(DEFAULT_DEVICE):
        return DEFAULT_DEVICE
    candidates = sorted(glob.glob("/dev/ttyUSB*"))
    if candidates:
        return candidates[0]
    raise FileNotFoundError(f"no Kobuki found: {DEFAULT_DEVICE} does not exist and there is no /dev/ttyUSB*")


DataCallback = Callable[[bytes, float], None]
"""Called on the event loop with each chunk read and its arrival time (loop clock, s)."""
StatusCallback = Callable[[LinkStatus], None]


class _Protocol(asyncio.Protocol):
    def __init__(self, link: SerialLink) -> None:
        self._link = link
        self.lost = asyncio.Event()

    def data_received(self, data: bytes) -> None:
        self._link._received(data)

    def connection_lost(self, exc: Exception | None) -> None:
        if exc is not None:
            self._link.info.last_error = str(exc)
        self.lost.set()


class SerialLink:
    """One supervised serial connection; ``start`` then ``write``; ``close`` when done."""

    def __init__(
        self,
        device: str,
        on_data: DataCallback,
        on_status: StatusCallback,
        *,
        baud: int = 115200,
        link_timeout_s: float = 0.1,
        first_bytes_timeout_s: float = 0.5,
        backoff_initial_s: float = 0.05,
        backoff_max_s: float = 2.0,
    ) -> None:
        self._configured = device
        self._on_data = on_data
        self._on_status = on_status
        self._baud = baud
        self._timeout_s = link_timeout_s
        self._first_timeout_s = max(first_bytes_timeout_s, link_timeout_s)
        self._backoff_initial_s = backoff_initial_s
        self._backoff_max_s = backoff_max_s
        self._transport: asyncio.Transport | None = None
        self._protocol: _Protocol | None = None
        self._task: asyncio.Task[None] | None = None
        self._last_rx_s: float | None = None
        self._up = asyncio.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self.info = LinkInfo(device=device)
        self.supervisor_errors = 0
        self._loss_logged_s = -math.inf
        self._losses_unlogged = 0
        """Unexpected failures the supervisor survived (logged with their traceback)."""
        self._log = get_logger("qbot2.serial")

    @property
    def status(self) -> LinkStatus:
        return self.info.status

    async def start(self) -> None:
        """Start the supervisor (returns at once; see :meth:`wait_up`)."""
        if self._task is None:
            self._loop = asyncio.get_running_loop()
            self._task = asyncio.create_task(self._supervise(), name="qbot2-serial")

    async def wait_up(self, timeout_s: float) -> bool:
        """Wait until valid packets are flowing; False on timeout."""
        try:
            await asyncio.wait_for(self._up.wait(), timeout_s)
        except TimeoutError:
            return False
        return True

    def write(self, data: bytes) -> bool:
        """Queue ``data`` for the wire (non-blocking); False when no port is open."""
        transport = self._transport
        if transport is None or transport.is_closing():
            return False
        transport.write(data)
        return True

    async def close(self) -> None:
        """Stop reconnecting and close the port.  Idempotent."""
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            await asyncio.wait({task})  # the task's own cancellation stays inside; ours propagates
            if not task.cancelled():
                task.result()  # a reconnect loop that failed says so, as before
        await self._close_transport()
        self._set_status(LinkStatus.CLOSED)

    # ------------------------------------------------------------------ internals

    def _set_status(self, status: LinkStatus) -> None:
        if status is self.info.status:
            return
        self.info.status = status
        if status is LinkStatus.UP:
            self._up.set()
        else:
            self._up.clear()
        self._on_status(status)

    def packet_received(self, arrival_s: float) -> None:
        """The owner decoded a valid (checksum-verified) packet that arrived at ``arrival_s``:
        the only thing that keeps the link up."""
        if self._transport is None:
            return  # a chunk delivered after the port was closed proves nothing about the next one
        self._last_rx_s = arrival_s
        self.info.packets += 1
        if self.info.status is not LinkStatus.UP:
            self._set_status(LinkStatus.UP)

    def _received(self, data: bytes) -> None:
        assert self._loop is not None
        self.info.bytes_received += len(data)
        self._on_data(data, self._loop.time())

    async def _open(self) -> None:
        device = resolve_device(self._configured)
        self.info.device = device
        loop = asyncio.get_running_loop()
        transport, protocol = await serial_asyncio_fast.create_serial_connection(
            loop,
            lambda: _Protocol(self),
            device,
            baudrate=self._baud,
            bytesize=serial.EIGHTBITS,
            parity=serial.PARITY_NONE,
            stopbits=serial.STOPBITS_ONE,
            xonxoff=False,
            rtscts=False,
            exclusive=True,
        )
        assert isinstance(protocol, _Protocol)
        self._transport, self._protocol = transport, protocol
        self.info.connects += 1
        self._log.info("serial_open", device=device, baud=self._baud)

    async def _close_transport(self) -> None:
        transport, protocol = self._transport, self._protocol
        self._transport = self._protocol = None
        if transport is not None:
            transport.abort()
        if protocol is not None:
            # The port is closed in the executor; wait so a reopen does not race the lock.
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(protocol.lost.wait(), 1.0)

    async def _watch(self, opened_s: float) -> str:
        """Why the connection ended: "disconnected", "silent" (valid packets stopped), "no data"
        (nothing ever arrived) or "no valid packet" (bytes arrived, none of them a packet)."""
        assert self._protocol is not None and self._loop is not None
        lost = self._protocol.lost
        period = self._timeout_s / 4.0
        while True:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(lost.wait(), period)
            if lost.is_set():
                return "disconnected"
            now = self._loop.time()
            if self._last_rx_s is None:
                if now - opened_s > self._first_timeout_s:
                    return "no valid packet" if self.info.bytes_received else "no data"
            elif now - self._last_rx_s > self._timeout_s:
                return "silent"

    async def _supervise(self) -> None:
        """Open, watch, and reopen the port for as long as the link lives.

        It never ends on its own: a failure it does not expect (a bug in the serial stack or in
        a status callback) is logged with its traceback, counted in ``supervisor_errors``, and
        handled like a lost link — the base halts on LOST, and the supervisor retries after the
        longest backoff.  Ending silently would leave the link down with nobody trying again."""
        backoff = self._backoff_initial_s
        while True:
            try:
                backoff = await self._connection(backoff)
            except Exception as exc:
                self.supervisor_errors += 1
                self.info.last_error = f"{type(exc).__name__}: {exc}"
                self._log.exception("serial_supervisor_error", device=self.info.device, retry_s=self._backoff_max_s)
                with contextlib.suppress(Exception):
                    self._set_status(LinkStatus.LOST)
                with contextlib.suppress(Exception):
                    await self._close_transport()
                await asyncio.sleep(self._backoff_max_s)
                backoff = self._backoff_max_s

    async def _connection(self, backoff: float) -> float:
        """One attempt: open, watch until the link is lost, close; returns the next backoff."""
        self._set_status(LinkStatus.CONNECTING if self.info.connects == 0 else LinkStatus.LOST)
        try:
            await self._open()
        except (serial.SerialException, OSError, ValueError) as exc:
            self.info.last_error = str(exc)
            self._log.debug("serial_open_failed", device=self.info.device, error=str(exc), retry_s=backoff)
            await asyncio.sleep(backoff)
            return min(2.0 * backoff, self._backoff_max_s)
        assert self._loop is not None
        self._last_rx_s = None
        self.info.bytes_received = self.info.packets = 0
        reason = await self._watch(self._loop.time())
        had_data = self._last_rx_s is not None
        self.info.losses += 1 if had_data else 0
        self._log_loss(reason, backoff)
        # Owner first (it may still write a stop), then the port.
        self._set_status(LinkStatus.LOST)
        await self._close_transport()
        if had_data:
            backoff = self._backoff_initial_s
        await asyncio.sleep(backoff)
        return min(2.0 * backoff, self._backoff_max_s)

    def _log_loss(self, reason: str, retry_s: float) -> None:
        """Warn about the first loss and then at most once per :data:`LOSS_LOG_PERIOD_S`."""
        assert self._loop is not None
        now = self._loop.time()
        self._losses_unlogged += 1
        if now - self._loss_logged_s < LOSS_LOG_PERIOD_S:
            return
        self._log.warning(
            "serial_link_lost", device=self.info.device, reason=reason, retry_s=retry_s,
            since_last_report=self._losses_unlogged,
        )
        self._loss_logged_s, self._losses_unlogged = now, 0

    def extra(self) -> dict[str, Any]:
        """Link facts for ``Base.info()``."""
        return {
            "link": self.info.status.value,
            "device": self.info.device,
            "connects": self.info.connects,
            "link_losses": self.info.losses,
            "link_bytes": self.info.bytes_received,
            "link_packets": self.info.packets,
            "last_error": self.info.last_error,
            "supervisor_errors": self.supervisor_errors,
        }
