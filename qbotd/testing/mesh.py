"""Multi-process mesh testing: a fleet file on free loopback ports with key pairs, and a supervised
``python -m qbotd.mesh.standalone`` process whose JSON lines are read."""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from qbotd.mesh import keys
from qbotd.mesh.standalone import free_ports


def write_fleet(tmp: Path, ids: list[str], security: str = "curve", timeout_s: float = 1.0) -> Path:
    ports = free_ports(2 * len(ids))
    lines = [f'[mesh]\nsecurity = "{security}"\npeer_timeout_s = {timeout_s}\nkeys_dir = "keys"\n']
    for i, rid in enumerate(ids):
        lines.append(
            f'[[robots]]\nid = "{rid}"\npub = "tcp://127.0.0.1:{ports[2 * i]}"\n'
            f'router = "tcp://127.0.0.1:{ports[2 * i + 1]}"\n'
        )
    path = tmp / "fleet.toml"
    path.write_text("\n".join(lines))
    if security == "curve":
        keys.generate(tmp / "keys", ids, force=True)
    return path


class MeshProcess:
    """One standalone mesh node in a subprocess; ``lines`` is a queue of its JSON output."""

    def __init__(self, fleet: Path, robot_id: str, *extra: str) -> None:
        self.robot_id = robot_id
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "qbotd.mesh.standalone", "--fleet", str(fleet), "--id", robot_id, *extra],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        self.lines: queue.Queue[dict[str, Any]] = queue.Queue()
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            try:
                self.lines.put(json.loads(line))
            except ValueError:
                continue

    def wait_for(self, predicate: Any, timeout_s: float) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                msg = self.lines.get(timeout=left)
            except queue.Empty:
                break
            if predicate(msg):
                return msg
        raise AssertionError(f"{self.robot_id}: condition not met within {timeout_s} s")

    def stop(self, sig: int = signal.SIGTERM) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                return self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                return self.proc.wait()
        return self.proc.returncode
