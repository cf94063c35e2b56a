"""The real daemon (``qbotd run --driver qbot2``, a subprocess) against the pty Kobuki.

The simulated Kobuki runs in this process's thread on a real pseudo-terminal; the daemon opens its
slave exactly as it would open ``/dev/kobuki``.  Checked through the control socket and the CLI:
base bring-up without a camera (stays stopped/manual), manual driving and odometry, the safety stop,
link loss and recovery, SIGTERM; with fakenect, the Kinect path through the daemon into a
detection, and frames stopping → wheels stopped.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from qbotd.codecs import kobuki as p
from qbotd.testing.checkout import REPO
from qbotd.testing.process import DaemonProcess
from qbotd.worldio.kobuki_pty import SimulatedKobuki

FAKENECT_LIB = Path("/usr/lib/x86_64-linux-gnu/fakenect/libfreenect.so")


@pytest.fixture(scope="module")
def shared() -> Iterator[tuple[DaemonProcess, SimulatedKobuki]]:
    """One daemon on one pty Kobuki for the bring-up, safety and link tests (in file order: each
    test leaves the daemon healthy; bring-up runs first and sees the fresh daemon)."""
    sim = SimulatedKobuki()
    sim.start()
    tmp = Path(tempfile.mkdtemp(prefix="qbot7-"))
    d = DaemonProcess(tmp, sim.device, "none")
    try:
        d.wait(lambda s: s["ready"], 15.0)
        yield d, sim
    finally:
        d.stop()
        sim.stop()
        shutil.rmtree(tmp, ignore_errors=True)


@pytest.fixture
def daemon(shared: tuple[DaemonProcess, SimulatedKobuki]) -> DaemonProcess:
    return shared[0]


@pytest.fixture
def shared_sim(shared: tuple[DaemonProcess, SimulatedKobuki]) -> SimulatedKobuki:
    return shared[1]


def wait_still(sim: SimulatedKobuki, timeout_s: float) -> None:
    """Until the base was last commanded zero and its wheels have stopped."""
    deadline = time.monotonic() + timeout_s
    while not (sim.last_base_control() == p.BaseControl(0, 0) and max(map(abs, sim.body.velocity())) < 1e-6):
        assert time.monotonic() < deadline, f"still moving: {sim.last_base_control()} {sim.body.velocity()}"
        time.sleep(0.02)


@pytest.mark.slow
def test_bring_up_without_camera_then_manual_driving(daemon: DaemonProcess, shared_sim: SimulatedKobuki) -> None:
    sim = shared_sim
    status = daemon.status()
    assert status["driver"] == "qbot2" and status["mode"] == "stopped"
    assert status["modes"] == ["manual", "stopped"]  # no camera: nothing that drives by itself
    assert status["pose_frame"] == "world"
    assert status["battery"]["voltage_v"] == pytest.approx(16.2)
    assert not status["safety"]["triggered"]
    assert not daemon.request("drive", linear_mps=0.2)["ok"]  # not in manual mode yet
    assert daemon.request("mode", mode="manual")["ok"]
    # the real CLI, as an operator would
    cli = subprocess.run(
        [sys.executable, "-m", "qbotd", "drive", "--socket", str(daemon.socket_path), "--linear", "0.25",
         "--angular", "0.3", "--duration", "1.5"],
        capture_output=True, text=True, timeout=30, cwd=REPO,
    )
    assert cli.returncode == 0, cli.stderr
    wait_still(sim, 5.0)  # command expiry (0.5 s), then the ramp down
    time.sleep(0.3)  # the daemon's odometry poll
    truth = sim.pose
    status = json.loads(
        subprocess.run(
            [sys.executable, "-m", "qbotd", "status", "--socket", str(daemon.socket_path), "--json"],
            capture_output=True, text=True, timeout=30, cwd=REPO,
        ).stdout
    )
    pose = status["pose"]
    # 1.5 s at 0.25 m/s is ~0.33 m after the ramps; a loaded machine delays the CLI's repeats, so
    # only "it drove" is asserted here — what is pinned is that odometry agrees with the truth.
    assert math.hypot(truth.x_m, truth.y_m) > 0.15
    assert math.hypot(pose["x_m"] - truth.x_m, pose["y_m"] - truth.y_m) < 0.02
    assert abs(pose["theta_rad"] - truth.theta_rad) < math.radians(2.0)
    if "base" in status:
        assert status["base"]["firmware_version"] == "1.2.0"


@pytest.mark.slow
def test_bumper_stops_the_daemon_driving(daemon: DaemonProcess, shared_sim: SimulatedKobuki) -> None:
    sim = shared_sim
    assert daemon.request("mode", mode="manual")["ok"]
    daemon.drive(0.3, 0.0, 1.0)
    assert sim.last_base_control() is not None and sim.last_base_control() != p.BaseControl(0, 0)
    sim.set_bumper(0x04)
    time.sleep(0.1)
    assert sim.last_base_control() == p.BaseControl(0, 0)  # within a few feedback periods
    status = daemon.wait(lambda s: s["safety"]["triggered"] and s["mode"] == "stopped")
    assert status["safety"]["active"] == ["bumper_left"]
    refused = daemon.request("mode", mode="follow")
    assert not refused["ok"]
    sim.set_bumper(0)
    daemon.wait(lambda s: not s["safety"]["triggered"])


@pytest.mark.slow
def test_link_loss_stops_and_the_daemon_recovers(daemon: DaemonProcess, shared_sim: SimulatedKobuki) -> None:
    sim = shared_sim
    assert daemon.request("mode", mode="manual")["ok"]
    daemon.drive(0.3, 0.0, 0.6)
    sim.set_silent(True)
    t0 = time.monotonic()
    # keep asking to drive during the outage: the base must only ever get stops
    while time.monotonic() - t0 < 0.7:
        daemon.request("drive", linear_mps=0.3, angular_radps=0.0)
        time.sleep(0.1)
    from qbotd.cli.client import format_status

    assert "  base:    Kobuki (QBot2 base)  link lost" in format_status(daemon.status())  # what `qbotd status` prints
    lost = [c for c in sim.base_controls() if c.arrival_s > t0 + 0.25]
    assert lost and all(c.command == p.BaseControl(0, 0) for c in lost if isinstance(c.command, p.BaseControl))
    assert daemon.proc.poll() is None
    sim.set_silent(False)
    deadline = time.monotonic() + 5.0
    while daemon.log().count("kobuki_link_up") < 2:
        assert time.monotonic() < deadline, daemon.log()[-3000:]
        time.sleep(0.05)
    assert "serial_link_lost" in daemon.log()
    before = sim.pose
    daemon.drive(0.2, 0.0, 0.7)
    assert sim.pose.x_m > before.x_m + 0.03  # driving works again after reconnecting


def test_sigterm_stops_the_wheels_and_exits_zero(tmp_path: Path, sim: SimulatedKobuki) -> None:
    d = DaemonProcess(tmp_path, sim.device, "none")
    try:
        d.wait(lambda s: s["ready"], 15.0)
        assert d.request("mode", mode="manual")["ok"]
        d.drive(0.3, 0.0, 0.5)
    finally:
        code = d.stop()
    assert code == 0
    assert sim.last_base_control() == p.BaseControl(0, 0)


def test_no_kobuki_is_a_clear_error(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "qbotd", "run", "--driver", "qbot2", "--serial", str(tmp_path / "nope"),
         "--camera", "none", "--socket", str(tmp_path / "s.sock")],
        capture_output=True, text=True, timeout=60, cwd=REPO,
    )
    assert proc.returncode != 0
    assert "no Kobuki answered" in proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr


def test_fake_camera_with_qbot2_is_refused(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "qbotd", "run", "--driver", "qbot2", "--serial", "/dev/null",
         "--socket", str(tmp_path / "s.sock"), "--set", "camera.kind=fake"],
        capture_output=True, text=True, timeout=60, cwd=REPO,
    )
    assert proc.returncode == 2
    assert "--camera none" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.slow
@pytest.mark.skipif(not FAKENECT_LIB.exists(), reason="fakenect missing: apt-get install libfreenect-dev libusb-1.0-0-dev")
def test_kinect_through_the_daemon_detects_frames_stopping_stop_the_wheels_and_it_recovers(
    tmp_path: Path, sim: SimulatedKobuki
) -> None:
    pytest.importorskip("freenect", reason="python binding 'freenect' not installed: pip install 'qbotd[kinect]'")
    from qbotd.core.camera import CameraIntrinsics
    from qbotd.core.geometry import Pose2D
    from qbotd.world.kinect_sensor import KinectNoise
    from qbotd.world.render import Renderer
    from qbotd.world.scene import CameraPose, RectRoom, Scene, Sphere
    from qbotd.worldio.fakenect import write_recording

    scene = Scene(spheres=(Sphere(2.0, 0.2, 0.12, 0.12, (235, 205, 30), is_target=True),), room=RectRoom(-3, -3, 5, 3))
    frame = Renderer(CameraIntrinsics(), KinectNoise.ideal()).render(scene, CameraPose(Pose2D()))
    rec = tmp_path / "rec"
    # 10 Hz: 3 s of frames, nothing for 1.5 s, then 8 s more (longer than the test: see fakenect.py)
    times = [0.1 * i for i in range(30)] + [4.5 + 0.1 * i for i in range(80)]
    write_recording(rec, [frame] * len(times), times_s=times)
    d = DaemonProcess(tmp_path, sim.device, "kinect", env={"LD_PRELOAD": str(FAKENECT_LIB), "FAKENECT_PATH": str(rec)})
    try:
        status = d.wait(lambda s: s["ready"] and s["target"] is not None and s["target"]["detected"], 20.0)
        assert status["camera"]["kind"] == "kinect"
        assert status["target"]["bearing_rad"] == pytest.approx(math.atan2(0.2, 1.9), abs=0.03)
        moving = d.wait(lambda s: s["mode"] == "follow" or s["command"]["linear_mps"] > 0.05, 10.0)
        assert moving["mode"] in ("detection", "follow")
        assert sim.last_base_control() != p.BaseControl(0, 0)  # following the ball
        status = d.wait(lambda s: s["camera"]["stalled"] and s["mode"] == "fault", 15.0)
        stalled_at = time.monotonic()
        assert "camera" in status["fault"]
        # wheels down to zero (the daemon's zero command is acceleration-limited: ≤ 0.5 m/s at 0.5 m/s²)
        wait_still(sim, 3.0)
        assert time.monotonic() - stalled_at < 3.0
        # frames resume after the gap: the fault clears and the robot looks for the ball again
        status = d.wait(lambda s: not s["camera"]["stalled"] and s["mode"] in ("detection", "follow"), 10.0)
        assert status["camera"]["stalls"] == 1
    finally:
        d.stop()


@pytest.mark.slow
@pytest.mark.skipif(not FAKENECT_LIB.exists(), reason="fakenect missing: apt-get install libfreenect-dev libusb-1.0-0-dev")
def test_a_hung_kinect_capture_stops_the_wheels_and_is_restarted_without_restarting_the_daemon(tmp_path: Path) -> None:
    """Issue #18 item 15, as ``qbotd bench faults`` runs it (``kinect_hang``): the capture process
    of a real ``qbotd run`` is SIGSTOPped while the robot drives towards the ball on the pty Kobuki
    (as a libfreenect call that never returns leaves it): the base reads a zero command, the
    daemon kills and restarts the capture process, frames resume and the robot is in detection or
    follow again — the same daemon process throughout."""
    pytest.importorskip("freenect", reason="python binding 'freenect' not installed: pip install 'qbotd[kinect]'")
    from qbotd.cli.bench.faults import ATTACKS
    from qbotd.cli.bench.kinect_hang import ZERO_ALLOWANCE_S, kinect_hang_attack

    assert ATTACKS["kinect_hang"].item == "15"  # one of `qbotd bench faults`' attacks

    result = kinect_hang_attack(tmp_path)
    log = (tmp_path / "daemon.log").read_text()
    assert result["ok"], f"{result}\n{log[-3000:]}"
    assert result["wheels_zero_s"] is not None and 0.0 < result["wheels_zero_s"] <= ZERO_ALLOWANCE_S
    assert result["capture_hangs"] == 1 and result["capture_restarts"] == 1 and result["same_daemon"]
    assert '"event": "kinect_capture_restarted"' in log and '"event": "camera frames resumed"' in log


@pytest.mark.slow
def test_two_qbot2_daemons_in_a_fleet_share_world_frame_poses(tmp_path: Path) -> None:
    """Two real daemons on two pty Kobukis join one CURVE mesh on loopback: each publishes its
    dead-reckoned pose in the shared world frame from its fleet.toml start pose, so each sees the
    other where it stands (peers accept only world-frame states; the QBot2's used to be "odom",
    and a fleet of real robots then used none of each other's poses)."""
    from qbotd.mesh import keys
    from qbotd.mesh.standalone import free_ports

    ports = free_ports(4)
    poses = {"qbot1": (-1.5, 0.0, 0.0), "qbot2": (1.5, 0.5, 180.0)}
    fleet = tmp_path / "fleet.toml"
    fleet.write_text("[mesh]\nsecurity = \"curve\"\nkeys_dir = \"keys\"\n" + "".join(
        f'[[robots]]\nid = "{rid}"\npub = "tcp://127.0.0.1:{ports[2 * i]}"\nrouter = "tcp://127.0.0.1:{ports[2 * i + 1]}"\n'
        f"start_pose = {{ x_m = {x}, y_m = {y}, theta_deg = {th} }}\n"
        for i, (rid, (x, y, th)) in enumerate(poses.items())
    ))
    keys.generate(tmp_path / "keys", list(poses), force=True)
    sims = [SimulatedKobuki() for _ in poses]
    daemons: list[DaemonProcess] = []
    try:
        for sim, rid in zip(sims, poses):
            sim.start()
            daemons.append(DaemonProcess(tmp_path, sim.device, "none", robot_id=rid, extra=("--fleet", str(fleet))))
        for d, rid in zip(daemons, poses):
            other = next(o for o in poses if o != rid)
            x, y, th = poses[other]

            def sees_other(_: dict[str, Any], d: DaemonProcess = d, other: str = other) -> bool:
                reply = d.request("fleet")
                rows = reply.get("result", {}).get("peers", []) if reply.get("ok") else []
                return any(r["id"] == other and r["alive"] for r in rows)

            d.wait(sees_other, 20.0)
            row = next(r for r in d.request("fleet")["result"]["peers"] if r["id"] == other)
            pose = row["pose"]
            assert pose["frame"] == "world", row
            assert (pose["x_m"], pose["y_m"]) == pytest.approx((x, y), abs=1e-6)
            assert math.degrees(pose["theta_rad"]) % 360.0 == pytest.approx(th % 360.0, abs=1e-3)
    finally:
        for d in daemons:
            d.stop()
        for sim in sims:
            sim.stop()
