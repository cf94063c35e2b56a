"""A real fleet on loopback: one ``qbotd world`` server and N ``qbotd run --driver fake`` daemons.

Every piece is its own OS process talking over TCP on 127.0.0.1: the world server (real time),
each daemon's fake driver to it, and the daemons to each other over the CURVE mesh (a fresh key
pair per robot in the run directory).  :class:`FleetProcesses` writes the fleet file, starts,
kills and restarts processes, and reads the ground truth from the world server
(``Status``: world time and true poses; the target's position follows from the scenario's
scripted path at that time).  Used by ``qbotd demo`` and the kill-one-of-three test.
Everything started is stopped by :meth:`close` (SIGTERM, then SIGKILL after a grace period).
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from qbotd.behaviors.encircle import spacing_errors_rad
from qbotd.mesh import keys
from qbotd.mesh.standalone import free_ports
from qbotd.world.scenario import load_scenario
from qbotd.world.target import TargetPath

SMALL_CAMERA = (
    "camera.width_px=320", "camera.height_px=240", "camera.fx_px=262.5", "camera.fy_px=262.5",
    "camera.cx_px=159.5", "camera.cy_px=119.5",
)
"""Quarter-size Kinect (same optics): three rendering daemons fit on a small machine."""


@dataclass(frozen=True, slots=True)
class Snapshot:
    """Ground truth at one instant, from the world server."""

    world_t_s: float
    target: tuple[float, float]
    poses: dict[str, tuple[float, float, float]]
    collisions: dict[str, int]

    def ring(self, robots: Sequence[str]) -> tuple[float, float, float]:
        """(worst spacing error deg, radius RMS m from ``radius``-less mean, min separation m)."""
        pts = [self.poses[r][:2] for r in robots if r in self.poses]
        spacing = math.degrees(max(spacing_errors_rad(self.target, pts), default=0.0))
        radii = [math.dist(p, self.target) for p in pts]
        sep = min((math.dist(a, b) for i, a in enumerate(pts) for b in pts[:i]), default=math.inf)
        return spacing, sum(radii) / max(1, len(radii)), sep


class FleetProcesses:
    """Start/stop a world server and robot daemons as subprocesses in ``run_dir``."""

    def __init__(
        self,
        run_dir: Path,
        robots: Sequence[str] = ("qbot1", "qbot2", "qbot3"),
        scenario: str = "",
        fleet_mode: str = "encircle",
        extra_sets: Sequence[str] = SMALL_CAMERA,
        security: str = "curve",
    ) -> None:
        self.run_dir = run_dir
        self.robots = list(robots)
        self.scenario = scenario
        self.fleet_mode = fleet_mode
        self.extra_sets = list(extra_sets)
        self.security = security
        self.procs: dict[str, subprocess.Popen[str]] = {}
        self._logs: dict[str, IO[str]] = {}
        ports = free_ports(1 + 2 * len(self.robots))
        self.world_endpoint = f"tcp://127.0.0.1:{ports[0]}"
        self.fleet_path = self._write_fleet(ports[1:])
        self.path = TargetPath(load_scenario(scenario))

    def _write_fleet(self, ports: list[int]) -> Path:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        lines = [f'[mesh]\nsecurity = "{self.security}"\nkeys_dir = "keys"\n']
        for i, rid in enumerate(self.robots):
            lines.append(f'[[robots]]\nid = "{rid}"\npub = "tcp://127.0.0.1:{ports[2 * i]}"\n'
                         f'router = "tcp://127.0.0.1:{ports[2 * i + 1]}"\n')
        path = self.run_dir / "fleet.toml"
        path.write_text("\n".join(lines))
        if self.security == "curve":
            keys.generate(self.run_dir / "keys", self.robots, force=True)
        return path

    def _spawn(self, name: str, argv: list[str]) -> subprocess.Popen[str]:
        log = self._logs.get(name)
        if log is None or log.closed:
            log = open(self.run_dir / f"{name}.log", "a")  # noqa: SIM115 - closed in close()
            self._logs[name] = log
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "QBOTD_RUNTIME_DIR": str(self.run_dir)}
        proc = subprocess.Popen(
            [sys.executable, "-m", "qbotd", *argv], stdout=log, stderr=subprocess.STDOUT, text=True,
            env=env, start_new_session=True,  # Ctrl-C in the terminal reaches only us; we stop them
        )
        self.procs[name] = proc
        return proc

    def start_world(self) -> None:
        argv = ["world", "--bind", self.world_endpoint, "--json"]
        if self.scenario:
            argv += ["--scenario", self.scenario]
        self._spawn("world", argv)

    def start_robot(self, rid: str, extra: Sequence[str] = ()) -> None:
        """Start (or restart) robot ``rid``'s daemon; ``extra`` are more ``qbotd run`` flags."""
        argv = ["run", "--driver", "fake", "--world", self.world_endpoint, "--robot-id", rid,
                "--fleet", str(self.fleet_path), "--socket", str(self.run_dir / f"{rid}.sock"),
                "--log-level", "info"]
        if self.fleet_mode:
            argv += ["--fleet-mode", self.fleet_mode]
        for item in self.extra_sets:
            argv += ["--set", item]
        self._spawn(rid, [*argv, *extra])

    def start(self) -> None:
        self.start_world()
        self.wait_world(20.0)
        for rid in self.robots:
            self.start_robot(rid)

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        proc = self.procs.get(name)
        if proc is not None and proc.poll() is None:
            proc.send_signal(sig)
            proc.wait(timeout=10)

    def alive(self, name: str) -> bool:
        proc = self.procs.get(name)
        return proc is not None and proc.poll() is None

    def close(self, grace_s: float = 5.0) -> dict[str, int]:
        """SIGTERM everything (robots first, then the world), SIGKILL what is left; exit codes."""
        order = [n for n in self.procs if n != "world"] + (["world"] if "world" in self.procs else [])
        for name in order:
            proc = self.procs[name]
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        codes: dict[str, int] = {}
        for name in order:
            proc = self.procs[name]
            try:
                codes[name] = proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                codes[name] = proc.wait()
        for log in self._logs.values():
            log.close()
        return codes

    # -- ground truth ---------------------------------------------------------------------------
    def snapshot(self) -> Snapshot | None:
        """The world server's status now (``None`` if it does not answer)."""
        return asyncio.run(self._status())

    async def _status(self) -> Snapshot | None:
        from qbotd.worldio.client import WorldClient, WorldLinkError

        client = WorldClient(self.world_endpoint, timeout_s=1.0)
        try:
            st = await client.status()
        except (WorldLinkError, OSError):
            return None
        finally:
            client.close()
        tgt = self.path.state(st.world_t_s)
        poses = {k: (p.x_m, p.y_m, p.theta_rad) for k, p in st.poses.items()}
        return Snapshot(st.world_t_s, (tgt.x_m, tgt.y_m), poses, dict(st.collisions))

    def wait_world(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.snapshot() is not None:
                return
            if not self.alive("world"):
                raise RuntimeError(f"qbotd world exited: see {self.run_dir / 'world.log'}")
            time.sleep(0.2)
        raise RuntimeError(f"qbotd world did not answer within {timeout_s} s")

    def fleet_status(self) -> dict[str, Any]:
        """``qbotd fleet status --json`` against this fleet (what the operator would see)."""
        out = subprocess.run(
            [sys.executable, "-m", "qbotd", "fleet", "status", "--fleet", str(self.fleet_path), "--json", "--listen", "1.0"],
            capture_output=True, text=True, timeout=30,
        )
        return json.loads(out.stdout) if out.returncode == 0 and out.stdout.strip() else {}
