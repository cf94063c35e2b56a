"""``qbotd run`` in a real subprocess on the QBot2 driver (a pty Kobuki's device), with a client
for its control socket."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from qbotd.daemon.control_socket import DaemonNotRunning, request
from qbotd.testing.checkout import REPO


class DaemonProcess:
    """``qbotd run`` in a subprocess plus an NDJSON client for its control socket."""

    def __init__(
        self, tmp_path: Path, device: str, camera: str, env: dict[str, str] | None = None,
        robot_id: str = "qbot7", extra: tuple[str, ...] = (),
    ) -> None:
        self.socket_path = tmp_path / f"{robot_id}.sock"
        self.log_path = tmp_path / f"{robot_id}.log"
        self._log = self.log_path.open("w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "qbotd", "run", "--driver", "qbot2", "--serial", device, "--camera", camera,
             "--socket", str(self.socket_path), "--robot-id", robot_id, *extra],
            stdout=self._log, stderr=subprocess.STDOUT, cwd=REPO, env={**os.environ, **(env or {})},
        )

    def request(self, cmd: str, **fields: Any) -> dict[str, Any]:
        """One control-socket request, the reply object (raises ``DaemonNotRunning``, an ``OSError``
        of sorts for callers that poll, when the daemon is not up yet)."""
        try:
            return request(self.socket_path, {"cmd": cmd, **fields}, timeout_s=5.0)
        except DaemonNotRunning as exc:
            raise ConnectionError(str(exc)) from None

    def status(self) -> dict[str, Any]:
        reply = self.request("status")
        assert reply["ok"], reply
        result: dict[str, Any] = reply["result"]
        return result

    def wait(self, what: Callable[[dict[str, Any]], bool], timeout_s: float = 10.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        last: dict[str, Any] = {}
        while time.monotonic() < deadline:
            assert self.proc.poll() is None, f"daemon exited {self.proc.returncode}:\n{self.log()}"
            try:
                last = self.status()
                if what(last):
                    return last
            except (OSError, ValueError):
                pass
            time.sleep(0.05)
        raise AssertionError(f"condition not reached; last status {last}\n{self.log()[-3000:]}")

    def drive(self, linear: float, angular: float, seconds: float) -> None:
        """Send ``drive`` at 10 Hz for ``seconds`` (the daemon must be in manual), each one accepted."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            reply = self.request("drive", linear_mps=linear, angular_radps=angular)
            assert reply["ok"], reply
            time.sleep(0.1)

    def log(self) -> str:
        self._log.flush()
        return self.log_path.read_text()

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        return self.proc.returncode
