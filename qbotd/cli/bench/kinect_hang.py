"""The ``kinect_hang`` fault (issue #18 item 15): the Kinect capture process hangs mid-drive.

A real ``qbotd run --driver qbot2 --camera kinect`` (a subprocess) on the pty Kobuki
(:class:`~qbotd.worldio.kobuki_pty.SimulatedKobuki`) with the Kinect replayed by the real libfreenect
through fakenect, following a rendered ball.  Once it drives, its capture process is SIGSTOPped —
what a libfreenect call that never returns does to it.  Measured: from the SIGSTOP to the base
reading a zero command (``wheels_zero_s``), and to the daemon streaming again from a restarted
capture process and back in detection or follow, with the same daemon process throughout.

The wheels cannot stop within 0.3 s here by design: a frame is only missing once the frame
timeout (``camera.frame_timeout_s``, 0.5 s) has passed, and the daemon's zero command is
acceleration-limited on top of that; ``ok`` asks for zero within
``frame_timeout_s + 1.5 s`` and for the recovery within 20 s.

:func:`kinect_hang_attack` returns one entry of ``qbotd bench faults --json``'s ``attacks``.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

FAKENECT_LIB = Path("/usr/lib/x86_64-linux-gnu/fakenect/libfreenect.so")
NAME = "kinect_hang"
FRAME_TIMEOUT_S = 0.5
ZERO_ALLOWANCE_S = FRAME_TIMEOUT_S + 1.5
RECOVERY_LIMIT_S = 20.0


def _result(ok: bool, wheels_zero_s: float | None, detail: str, **facts: Any) -> dict[str, Any]:
    return {"name": NAME, "wheels_zero_s": wheels_zero_s, "ok": ok, "detail": detail, **facts}


def _unavailable() -> str:
    if not FAKENECT_LIB.exists():
        return f"{FAKENECT_LIB} missing: apt-get install libfreenect-dev libusb-1.0-0-dev"
    probe = "import sys, os; sys.setdlopenflags(os.RTLD_LAZY | os.RTLD_GLOBAL); import freenect"
    env = {**os.environ, "LD_PRELOAD": str(FAKENECT_LIB), "FAKENECT_PATH": "/nonexistent"}
    if subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, timeout=60).returncode != 0:
        return "python binding 'freenect' not installed: pip install 'qbotd[kinect]' (needs libfreenect-dev)"
    return ""


def _write_ball_recording(path: Path) -> None:
    """10 s at 10 Hz of a ball 2 m ahead (each capture process replays it from its start)."""
    from qbotd.core.camera import CameraIntrinsics
    from qbotd.core.geometry import Pose2D
    from qbotd.world.kinect_sensor import KinectNoise
    from qbotd.world.render import Renderer
    from qbotd.world.scene import CameraPose, RectRoom, Scene, Sphere
    from qbotd.worldio.fakenect import write_recording

    scene = Scene(spheres=(Sphere(2.0, 0.2, 0.12, 0.12, (235, 205, 30), is_target=True),), room=RectRoom(-3, -3, 5, 3))
    frame = Renderer(CameraIntrinsics(), KinectNoise.ideal()).render(scene, CameraPose(Pose2D()))
    write_recording(path, [frame] * 100, rate_hz=10.0)


def _wait(what: Callable[[], Any], timeout_s: float, poll_s: float = 0.02) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = what()
        if value:
            return value
        time.sleep(poll_s)
    return None


def kinect_hang_attack(workdir: Path | None = None) -> dict[str, Any]:
    """Run the attack once (about 15 s); ``ok`` false with the reason when it cannot run here."""
    missing = _unavailable()
    if missing:
        return _result(False, None, f"not run: {missing}")
    from qbotd.codecs import kobuki as p
    from qbotd.daemon.control_socket import DaemonNotRunning, request
    from qbotd.worldio.kobuki_pty import SimulatedKobuki

    own = workdir is None
    root = Path(tempfile.mkdtemp(prefix="qbotd-kinect-hang-")) if workdir is None else workdir
    sock = root / "q.sock"
    _write_ball_recording(root / "rec")
    sim = SimulatedKobuki()
    sim.start()
    log = (root / "daemon.log").open("wb")
    env = {**os.environ, "LD_PRELOAD": str(FAKENECT_LIB), "FAKENECT_PATH": str(root / "rec")}
    daemon = subprocess.Popen(
        [sys.executable, "-m", "qbotd", "run", "--driver", "qbot2", "--serial", sim.device, "--camera", "kinect",
         "--socket", str(sock), "--robot-id", "hang1", "--set", f"camera.frame_timeout_s={FRAME_TIMEOUT_S}"],
        stdout=log, stderr=subprocess.STDOUT, env=env,
    )

    def status() -> dict[str, Any] | None:
        if daemon.poll() is not None:
            raise RuntimeError(f"the daemon exited ({daemon.returncode}); see {root / 'daemon.log'}")
        try:
            reply = request(sock, {"cmd": "status"}, timeout_s=2.0)
        except (DaemonNotRunning, OSError, ValueError):
            return None
        result: dict[str, Any] | None = reply.get("result") if reply.get("ok") else None
        return result

    try:
        driving = _wait(lambda: (s := status()) and s["ready"] and s["command"]["linear_mps"] > 0.05 and s, 30.0)
        if not driving:
            return _result(False, None, "the daemon never drove towards the ball on the Kinect replay")
        hung_pid = driving["camera"]["device"]["capture_pid"]
        os.kill(hung_pid, signal.SIGSTOP)
        t0 = time.monotonic()
        zero = _wait(
            lambda: next((c.arrival_s for c in sim.base_controls() if c.arrival_s > t0
                          and c.command == p.BaseControl(0, 0)), None), ZERO_ALLOWANCE_S + 3.0)
        wheels_zero_s = zero - t0 if zero is not None else None
        recovered = _wait(
            lambda: (s := status()) and not s["camera"]["stalled"] and s["mode"] in ("detection", "follow")
            and s["camera"]["device"]["capture_restarts"] >= 1 and s, RECOVERY_LIMIT_S, poll_s=0.05)
        recovered_s = time.monotonic() - t0 if recovered else None
        device = recovered["camera"]["device"] if recovered else {}
        facts = {"recovered_s": recovered_s, "capture_restarts": device.get("capture_restarts"),
                 "capture_hangs": device.get("capture_hangs"), "same_daemon": daemon.poll() is None}
        ok = (wheels_zero_s is not None and wheels_zero_s <= ZERO_ALLOWANCE_S and recovered_s is not None
              and device.get("capture_pid") not in (None, hung_pid) and daemon.poll() is None)
        detail = (
            f"capture process SIGSTOPped while driving: zero command after {wheels_zero_s:.2f} s; "
            if wheels_zero_s is not None else "capture process SIGSTOPped while driving: no zero command; "
        ) + (
            f"killed and restarted, streaming and in {recovered['mode']} again after {recovered_s:.1f} s, same daemon"
            if recovered and recovered_s is not None else f"not recovered within {RECOVERY_LIMIT_S:g} s"
        )
        return _result(ok, wheels_zero_s, detail, **facts)
    except RuntimeError as exc:
        return _result(False, None, str(exc))
    finally:
        if daemon.poll() is None:
            daemon.send_signal(signal.SIGTERM)
            try:
                daemon.wait(10.0)
            except subprocess.TimeoutExpired:
                daemon.kill()
                daemon.wait()
        log.close()
        sim.stop()
        if own:
            shutil.rmtree(root, ignore_errors=True)


def main() -> int:
    """``python -m qbotd.cli.bench.kinect_hang``: the attack alone, as JSON (``qbotd bench faults --only kinect_hang``
    runs it among the others)."""
    print(json.dumps(kinect_hang_attack(), sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
