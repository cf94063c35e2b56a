"""The base guard: a tiny separate process that stops the Kobuki when the daemon cannot.

The Kobuki's firmware has no command timeout: it drives at the last Base Control it read until it
reads another.  The base's own watchdog (``limits.command_timeout_s``) runs on the daemon's event
loop, so it dies with the daemon: after SIGKILL, SIGSTOP, a hung loop or a crash the base would
keep driving until systemd restarts the service, seconds later.  The guard closes that gap:

- :class:`GuardLink` (daemon side) spawns ``python -m qbotd.drivers.qbot2.guard`` in its own
  session (a terminal's Ctrl-C / Ctrl-Z do not reach it) with the read end of a pipe, and writes
  one heartbeat byte down the pipe with every command the base sends (≥ 50 Hz while the loop runs).
- the guard (this module's :func:`main`) opens the same serial device write-only and never reads
  it (the daemon owns the feedback stream).  When no heartbeat arrives for ``timeout_s`` (the
  daemon is stopped or its loop is stuck) it writes a zero Base Control at once and repeats it
  every ``repeat_s`` until heartbeats resume; when the pipe reaches end-of-file (the daemon
  exited, however it died) it writes the stop a few times and exits.

It depends on nothing but the standard library and the Kobuki codec, holds no state worth losing,
never blocks on its own log (stderr lines are dropped when nobody reads them), and reopens the
device after a USB reconnect.  ``qbotd guard stop`` (systemd's ``ExecStopPost=``) writes the same
zero command once the service is gone, whatever killed it.  docs/hardware.md, "The base guard".
"""

from __future__ import annotations

import argparse
import os
import select
import signal
import subprocess
import sys
import termios
import time
import tty

from qbotd.codecs import kobuki as p

STOP_PACKET = p.velocity_packet(0.0, 0.0, p.FIRMWARE_WHEEL_BASE_M)
"""A complete Base Control packet with speed 0 and radius 0."""
DEFAULT_TIMEOUT_S = 0.15
"""No heartbeat for this long: stop the base (the daemon beats at 50 Hz)."""
REPEAT_S = 0.1
"""While the heartbeat is missing, the stop is repeated this often (a lost packet is not final)."""
REOPEN_S = 0.5
EXIT_STOPS = 3


def _log(message: str) -> None:
    """One line on stderr, dropped when stderr cannot take it now: the guard never blocks on it."""
    try:
        ready = select.select([], [2], [], 0.0)[1]
        if ready:
            os.write(2, f"qbotd-guard[{os.getpid()}]: {message}\n".encode())
    except OSError:
        pass


def open_device(path: str) -> int | None:
    """Open ``path`` write-only, raw 115200 8N1, never as the controlling terminal; None on failure."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_NOCTTY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        _log(f"cannot open {path}: {exc.strerror}")
        return None
    try:
        tty.setraw(fd)
        attrs = termios.tcgetattr(fd)
        attrs[2] |= termios.CLOCAL | termios.CREAD
        attrs[4] = attrs[5] = termios.B115200
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
    except termios.error:
        pass  # not a tty (a test's fifo): the bytes still go out
    return fd


def write_stop(fd: int | None) -> bool:
    """One zero Base Control; False when it could not be written (no device, buffer full, unplugged)."""
    if fd is None:
        return False
    try:
        return os.write(fd, STOP_PACKET) == len(STOP_PACKET)
    except OSError:
        return False


def stop_device(path: str, count: int = EXIT_STOPS, spacing_s: float = 0.02) -> int:
    """Open ``path``, write ``count`` stops ``spacing_s`` apart; returns how many were written."""
    fd = open_device(path)
    written = 0
    try:
        for i in range(count):
            written += write_stop(fd)
            if i + 1 < count:
                time.sleep(spacing_s)
    finally:
        if fd is not None:
            os.close(fd)
    return written


def guard(device: str, heartbeat_fd: int, timeout_s: float = DEFAULT_TIMEOUT_S, repeat_s: float = REPEAT_S) -> int:
    """The guard's loop: watch the heartbeat, stop the base when it stops.  Returns the exit code."""
    fd = open_device(device)
    reopen_s = time.monotonic() + REOPEN_S
    last_beat = time.monotonic()
    silent = False
    next_stop = 0.0
    stops = 0
    poller = select.poll()
    poller.register(heartbeat_fd, select.POLLIN)
    if fd is not None:
        poller.register(fd, 0)  # only POLLHUP / POLLERR: the device went away
    _log(f"guarding {device} (heartbeat timeout {timeout_s:g} s)")
    while True:
        now = time.monotonic()
        deadline = next_stop if silent else last_beat + timeout_s
        wait_ms = max(0, int((deadline - now) * 1000.0) + 1)
        for ready_fd, events in poller.poll(wait_ms):
            if ready_fd == heartbeat_fd:
                try:
                    data = os.read(heartbeat_fd, 4096)
                except BlockingIOError:
                    continue
                if not data:
                    for _ in range(EXIT_STOPS):
                        write_stop(fd)
                        time.sleep(0.02)
                    _log(f"daemon gone: base stopped, exiting ({stops} stops while it was silent)")
                    return 0
                last_beat = time.monotonic()
                if silent:
                    silent = False
                    _log("heartbeat resumed")
            elif fd is not None and ready_fd == fd and events & (select.POLLHUP | select.POLLERR):
                poller.unregister(fd)
                os.close(fd)
                fd = None
                reopen_s = time.monotonic() + REOPEN_S
                _log(f"{device} hung up; reopening")
        now = time.monotonic()
        if fd is None and now >= reopen_s:
            fd = open_device(device)
            reopen_s = now + REOPEN_S
            if fd is not None:
                poller.register(fd, 0)
        if not silent and now - last_beat > timeout_s:
            silent = True
            next_stop = now
            _log(f"no heartbeat for {now - last_beat:.3f} s: stopping the base")
        if silent and now >= next_stop:
            stops += write_stop(fd)
            next_stop = now + repeat_s


class GuardLink:
    """The daemon's end: spawn the guard, beat, and let it go on :meth:`close`."""

    def __init__(self, device: str, timeout_s: float = DEFAULT_TIMEOUT_S) -> None:
        self.device = device
        self.timeout_s = timeout_s
        self._proc: subprocess.Popen[bytes] | None = None
        self._beat_fd = -1
        self.spawns = 0
        self.beats_dropped = 0

    def start(self) -> None:
        """Spawn the guard process (idempotent while it runs)."""
        if self._proc is not None and self._proc.poll() is None:
            return
        self._close_pipe()
        read_fd, write_fd = os.pipe()
        os.set_blocking(write_fd, False)
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "qbotd.drivers.qbot2.guard", "--device", self.device,
                 "--heartbeat-fd", str(read_fd), "--timeout-s", repr(self.timeout_s)],
                pass_fds=(read_fd,), start_new_session=True, stdin=subprocess.DEVNULL,
            )
        except BaseException:
            os.close(write_fd)
            raise
        finally:
            os.close(read_fd)
        self._beat_fd = write_fd
        self.spawns += 1

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc is not None else None

    @property
    def alive(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def beat(self) -> None:
        """One heartbeat (non-blocking: a guard that is behind loses beats, not the loop's time)."""
        if self._beat_fd < 0:
            return
        try:
            os.write(self._beat_fd, b".")
        except BlockingIOError:
            self.beats_dropped += 1
        except OSError:  # EPIPE: the guard died; a new one is spawned on the next beat
            self._close_pipe()
            self.start()

    def _close_pipe(self) -> None:
        if self._beat_fd >= 0:
            os.close(self._beat_fd)
            self._beat_fd = -1

    def close(self, timeout_s: float = 1.0) -> None:
        """End the heartbeat: the guard writes its last stops and exits (killed if it does not)."""
        self._close_pipe()
        proc, self._proc = self._proc, None
        if proc is None:
            return
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()

    def info(self) -> dict[str, object]:
        return {"guard_pid": self.pid, "guard_alive": self.alive, "guard_spawns": self.spawns}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m qbotd.drivers.qbot2.guard", description=__doc__.splitlines()[0])
    parser.add_argument("--device", required=True)
    parser.add_argument("--heartbeat-fd", type=int, required=True)
    parser.add_argument("--timeout-s", type=float, default=DEFAULT_TIMEOUT_S)
    args = parser.parse_args(argv)

    def on_term(_signum: int, _frame: object) -> None:
        # systemd stops the whole unit at once: one last stop, whatever the daemon managed.
        stop_device(args.device, count=1)
        os._exit(0)

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    return guard(args.device, args.heartbeat_fd, args.timeout_s)


if __name__ == "__main__":
    raise SystemExit(main())
