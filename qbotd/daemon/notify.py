"""The systemd notify protocol (sd_notify(3)) without libsystemd: datagrams to ``$NOTIFY_SOCKET``.

``READY=1`` when startup passes, ``STATUS=…`` on every mode change, ``WATCHDOG=1`` from the control
loop (at most every half ``WatchdogSec``, so a hung loop gets the service restarted) and
``STOPPING=1`` on shutdown.  Addresses starting with ``@`` are Linux abstract-namespace sockets.
Without ``$NOTIFY_SOCKET`` (not run by systemd) every call is a no-op.  Sending never blocks and
never raises: the service manager going away must not stop a robot.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping

from qbotd.core.logsetup import get_logger

_log = get_logger("notify")


def _address(raw: str) -> str | None:
    if raw.startswith("@"):
        return "\0" + raw[1:]
    if raw.startswith("/"):
        return raw
    return None


class Notifier:
    """Sends notify messages; built from the environment with :meth:`from_env`."""

    def __init__(self, address: str | None, watchdog_interval_s: float | None = None) -> None:
        self._address = _address(address) if address else None
        self._sock: socket.socket | None = None
        self.watchdog_interval_s = watchdog_interval_s
        """How often to send WATCHDOG=1 (half of WATCHDOG_USEC), ``None`` when no watchdog is set."""
        self._last_watchdog_s = -float("inf")
        self.sent = 0
        self.failed = 0
        if address and self._address is None:
            _log.warning("notify socket ignored", notify_socket=address, reason="not a path or @name")

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None) -> Notifier:
        """Read ``NOTIFY_SOCKET``, ``WATCHDOG_USEC`` and ``WATCHDOG_PID`` as systemd sets them."""
        env = os.environ if env is None else env
        interval: float | None = None
        usec = env.get("WATCHDOG_USEC", "")
        pid = env.get("WATCHDOG_PID", "")
        if usec.isdigit() and int(usec) > 0 and (not pid or pid == str(os.getpid())):
            interval = int(usec) / 2e6
        return cls(env.get("NOTIFY_SOCKET") or None, interval)

    @property
    def enabled(self) -> bool:
        return self._address is not None

    def send(self, **fields: str | int) -> bool:
        """Send ``KEY=value`` lines in one datagram, e.g. ``send(READY=1, STATUS="detection")``.

        A newline inside a value becomes a space: a STATUS quoting a mode change's cause (which
        may carry a mesh sender's or a file's name) must not add assignments such as ``STOPPING=1``.
        """
        if self._address is None:
            return False
        payload = "\n".join(f"{key}={str(value).replace(chr(10), ' ')}" for key, value in fields.items()).encode()
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self._sock.setblocking(False)
            self._sock.sendto(payload, self._address)
        except OSError as exc:
            self.failed += 1
            if self.failed == 1:
                _log.warning("notify failed", error=str(exc))
            return False
        self.sent += 1
        return True

    def ready(self, status: str) -> bool:
        return self.send(READY=1, STATUS=status, MAINPID=os.getpid())

    def status(self, status: str) -> bool:
        return self.send(STATUS=status)

    def stopping(self, status: str = "stopping") -> bool:
        return self.send(STOPPING=1, STATUS=status)

    def watchdog(self, now_s: float) -> bool:
        """Send WATCHDOG=1 when at least ``watchdog_interval_s`` passed since the last one."""
        if self.watchdog_interval_s is None or now_s - self._last_watchdog_s < self.watchdog_interval_s:
            return False
        self._last_watchdog_s = now_s
        return self.send(WATCHDOG=1)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
