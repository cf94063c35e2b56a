"""The real Kinect driver through the real ``freenect`` module, replaying fakenect recordings.

Each test runs a subprocess with ``LD_PRELOAD`` = Debian's fakenect and ``FAKENECT_PATH`` = a
recording written by :func:`qbotd.worldio.fakenect.write_recording` from frames of the synthetic
Kinect renderer, so the production code path (the capture process importing the binding, the
sync API, depth conversion, the shared-memory ring, the latest-value slot, fault detection, the
restart of a hung capture process) runs unchanged.  Skipped with the reason when libfreenect or
the binding is missing (CI installs libfreenect-dev + libusb-1.0-0-dev and ``qbotd[kinect]``).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from qbotd.core.camera import CameraIntrinsics, CameraMount
from qbotd.core.geometry import Pose2D
from qbotd.worldio.fakenect import write_recording

FAKENECT_LIB = Path("/usr/lib/x86_64-linux-gnu/fakenect/libfreenect.so")
BALL = (2.0, 0.3)  # robot frame, metres
BALL_RADIUS_M = 0.12


def _freenect_importable() -> bool:
    probe = "import sys, os; sys.setdlopenflags(os.RTLD_LAZY | os.RTLD_GLOBAL); import freenect"
    env = {**os.environ, "LD_PRELOAD": str(FAKENECT_LIB), "FAKENECT_PATH": "/nonexistent"}
    return subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, timeout=30).returncode == 0


needs_fakenect = pytest.mark.skipif(
    not FAKENECT_LIB.exists(), reason=f"{FAKENECT_LIB} missing: apt-get install libfreenect-dev libusb-1.0-0-dev"
)


@pytest.fixture(scope="module")
def freenect_ok() -> None:
    if not _freenect_importable():
        pytest.skip("python binding 'freenect' not installed: pip install 'qbotd[kinect]' (needs libfreenect-dev)")


def ball_frames(n: int) -> list[tuple[np.ndarray[Any, Any], np.ndarray[Any, Any]]]:
    from qbotd.world.kinect_sensor import KinectNoise
    from qbotd.world.render import Renderer
    from qbotd.world.scene import CameraPose, RectRoom, Scene, Sphere

    scene = Scene(
        spheres=(Sphere(BALL[0], BALL[1], BALL_RADIUS_M, BALL_RADIUS_M, (235, 205, 30), is_target=True),),
        room=RectRoom(-3.0, -3.0, 5.0, 3.0),
    )
    renderer = Renderer(CameraIntrinsics(), KinectNoise.ideal())
    rgb, depth = renderer.render(scene, CameraPose(Pose2D()))
    return [(rgb, depth)] * n


SCRIPT = textwrap.dedent(
    """
    import asyncio, json, os, sys, time
    from qbotd.drivers.qbot2.kinect import CameraFault, KinectCamera

    async def main():
        want = int(sys.argv[1])
        cam = KinectCamera(frame_timeout_s=0.5)
        await cam.start()
        frames = []
        for _ in range(want):
            frames.append(await cam.read_frame())
        result = {"seqs": [f.seq for f in frames], "depth_mode": cam.depth_mode}
        if frames:
            result.update(shape_rgb=list(frames[-1].rgb.shape), shape_depth=list(frames[-1].depth_mm.shape),
                          dtype_depth=str(frames[-1].depth_mm.dtype))
        if sys.argv[2] == "detect":
            from qbotd.core.camera import CameraMount
            from qbotd.perception.pipeline import VisionPipeline
            from qbotd.perception.settings import VisionSettings
            obs = VisionPipeline(VisionSettings(), frames[-1].intrinsics, CameraMount()).process(frames[-1]).target
            result["target"] = {"detected": obs.detected, "bearing_rad": obs.bearing_rad,
                                "range_m": obs.range_m, "x_m": obs.x_m, "y_m": obs.y_m, "reason": obs.reason}
        if sys.argv[2] == "depth":
            result["depth_row"] = frames[-1].depth_mm[240, ::64].tolist()
            result["depth_top"] = frames[-1].depth_mm[5, ::64].tolist()
            result["rgb_pixel"] = frames[-1].rgb[240, 320].tolist()
        if sys.argv[2] == "until_fault":
            last = time.monotonic()
            try:
                while True:
                    await cam.read_frame()
                    last = time.monotonic()
            except CameraFault as exc:
                result["fault"] = str(exc)
                result["fault_after_s"] = time.monotonic() - last
                result["status"] = cam.info()["status"]
        print("RESULT " + json.dumps(result), flush=True)
        os._exit(0)  # a capture thread parked inside libfreenect cannot be joined

    asyncio.run(main())
    """
)


def run_camera(recording: Path | None, *args: str, preload: bool = True, prelude: str = "", script: str = SCRIPT) -> dict[str, Any]:
    env = dict(os.environ)
    if preload:
        env["LD_PRELOAD"] = str(FAKENECT_LIB)
        env["FAKENECT_PATH"] = str(recording)
    else:
        env.pop("LD_PRELOAD", None)
    proc = subprocess.run(
        [sys.executable, "-c", prelude + script, *args], env=env, capture_output=True, text=True, timeout=90
    )
    lines = [line for line in proc.stdout.splitlines() if line.startswith("RESULT ")]
    assert proc.returncode == 0 and lines, f"rc={proc.returncode}\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
    result: dict[str, Any] = json.loads(lines[-1][len("RESULT ") :])
    return result


@needs_fakenect
@pytest.mark.slow
def test_kinect_driver_on_a_recording_detects_the_ball(tmp_path: Path, freenect_ok: None) -> None:
    frames = ball_frames(40)
    write_recording(tmp_path / "rec", frames)
    result = run_camera(tmp_path / "rec", "8", "detect")
    assert result["seqs"] == list(range(8))
    assert result["shape_rgb"] == [480, 640, 3] and result["shape_depth"] == [480, 640]
    assert result["dtype_depth"] == "uint16" and result["depth_mode"] == "raw11"
    target = result["target"]
    assert target["detected"], target["reason"]
    mount = CameraMount()
    true_bearing = math.atan2(BALL[1], BALL[0] - mount.forward_m)
    assert target["bearing_rad"] == pytest.approx(true_bearing, abs=0.02)
    assert target["x_m"] == pytest.approx(BALL[0], abs=0.1)
    assert target["y_m"] == pytest.approx(BALL[1], abs=0.05)


@needs_fakenect
def test_frames_stopping_raise_camera_fault(tmp_path: Path, freenect_ok: None) -> None:
    # a 1.5 s gap in the recording: frames stop, the driver must notice within 0.5 s
    times = [i / 30 for i in range(6)] + [1.7 + i / 30 for i in range(30)]
    write_recording(tmp_path / "rec", ball_frames(len(times)), times_s=times)
    result = run_camera(tmp_path / "rec", "3", "until_fault")
    assert "no frame from the Kinect" in result["fault"]
    assert 0.45 <= result["fault_after_s"] < 2.0
    assert result["status"] == "streaming"  # the thread is still waiting, not crashed
    assert result["seqs"] == [0, 1, 2]


@needs_fakenect
def test_depth_comes_back_in_millimetres(tmp_path: Path, freenect_ok: None) -> None:
    ramp = np.tile(np.linspace(500, 4000, 640).astype(np.uint16), (480, 1))
    ramp[:10] = 0
    rgb = np.zeros((480, 640, 3), np.uint8)
    rgb[..., 0] = 200
    write_recording(tmp_path / "rec", [(rgb, ramp)] * 10)
    result = run_camera(tmp_path / "rec", "2", "depth")
    row = np.array(result["depth_row"], dtype=float)
    expected = ramp[240, ::64].astype(float)
    assert np.all(np.abs(row - expected) <= 0.013 * expected + 2)  # 11-bit quantisation
    assert result["depth_top"] == [0] * len(result["depth_top"])  # no reading stays 0
    assert result["rgb_pixel"] == [200, 0, 0]  # RGB order kept


def test_missing_binding_says_what_to_install(tmp_path: Path) -> None:
    """The capture process cannot import the binding: ``start()`` raises KinectUnavailable with
    the child's message (a ``freenect`` on PYTHONPATH that fails as a missing one would)."""
    (tmp_path / "freenect.py").write_text('raise ImportError("No module named \'freenect\'")\n')
    code = textwrap.dedent(
        """
        import asyncio
        from qbotd.drivers.qbot2.kinect import KinectCamera, KinectUnavailable
        try:
            asyncio.run(KinectCamera().start())
        except KinectUnavailable as exc:
            print("MESSAGE", exc)
        """
    )
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env)
    assert "MESSAGE" in proc.stdout, proc.stderr
    assert "libfreenect-dev" in proc.stdout and "libusb-1.0-0-dev" in proc.stdout
    assert "qbotd[kinect]" in proc.stdout and "--camera none" in proc.stdout
    assert "No module named 'freenect'" in proc.stdout


@pytest.mark.skipif(not Path("/usr/lib/x86_64-linux-gnu/libfreenect.so.0.5").exists(), reason="libfreenect0.5 not installed")
def test_no_kinect_plugged_in_is_a_fault_not_a_hang(freenect_ok: None) -> None:
    result = run_camera(None, "0", "until_fault", preload=False)
    assert "no Kinect at index 0" in result["fault"]
    assert result["status"] == "fault"
    assert result["depth_mode"] == "registered"  # a real device gets registered depth


def test_kinect_refuses_other_image_sizes() -> None:
    from qbotd.drivers.qbot2.kinect import KinectCamera

    with pytest.raises(ValueError, match="640×480"):
        KinectCamera(CameraIntrinsics(width_px=320, height_px=240))


async def test_the_first_frame_may_take_longer_than_the_steady_frame_timeout() -> None:
    """A Kinect takes a second or more to start streaming after it is opened: until its first
    frame the camera waits ``first_frame_timeout_s`` (the daemon's startup allowance), not the
    steady ``frame_timeout_s`` — which used to fault every slow boot.  (No libfreenect needed: the
    reader thread's hand-over is driven directly.)"""
    import asyncio

    from qbotd.core.robot import RgbdFrame
    from qbotd.drivers.qbot2.kinect import CameraFault, KinectCamera

    cam = KinectCamera(frame_timeout_s=0.05, first_frame_timeout_s=2.0)
    cam._started = True  # frames come from _publish below (what the reader thread calls)
    frame = RgbdFrame(np.zeros((480, 640, 3), np.uint8), np.zeros((480, 640), np.uint16), 1.0, 0, CameraIntrinsics())
    loop = asyncio.get_running_loop()
    loop.call_later(0.3, cam._publish, frame)  # six steady timeouts after the read began
    t0 = loop.time()
    assert (await cam.read_frame()).seq == 0
    assert loop.time() - t0 >= 0.25
    t1 = loop.time()
    with pytest.raises(CameraFault, match="for 0.05 s"):  # from then on the steady timeout holds
        await cam.read_frame()
    assert loop.time() - t1 < 1.0


HANG_SCRIPT = textwrap.dedent(
    """
    import asyncio, json, os, signal, sys, time
    from qbotd.drivers.qbot2.kinect import CameraFault, KinectCamera

    def dead(pid):
        try:
            with open(f"/proc/{pid}/stat") as f:
                return f.read().rsplit(")", 1)[1].split()[0] == "Z"
        except FileNotFoundError:
            return True

    async def main():
        how = sys.argv[1]
        cam = KinectCamera(frame_timeout_s=0.5, retry_s=0.3)
        await cam.start()
        seqs = [(await cam.read_frame()).seq for _ in range(3)]
        first_pid = cam.capture_pid
        result = {"first_pid": first_pid}
        if how == "orphan":  # the daemon dies without closing the camera
            print("RESULT " + json.dumps(result), flush=True)
            os._exit(0)
        t0 = time.monotonic()
        if how == "sigstop":
            os.kill(first_pid, signal.SIGSTOP)
        elif how == "sigkill":
            os.kill(first_pid, signal.SIGKILL)
        try:
            while True:  # "gap": the recording stops, libfreenect blocks in sync_get_depth
                seqs.append((await cam.read_frame()).seq)
                t0 = time.monotonic()
        except CameraFault as exc:
            result["fault"] = str(exc)
            result["fault_after_s"] = time.monotonic() - t0
        result["status_at_fault"] = cam.info()["status"]
        deadline = time.monotonic() + 30
        while True:
            try:
                seqs.append((await cam.read_frame()).seq)
                break
            except CameraFault as exc:
                result["later_fault"] = str(exc)
                assert time.monotonic() < deadline, "frames never resumed"
        result["resumed_after_s"] = time.monotonic() - t0
        seqs += [(await cam.read_frame()).seq for _ in range(3)]
        result.update(seqs=seqs, info=cam.info(), first_dead=dead(first_pid))
        second_pid = cam.capture_pid
        await cam.close()
        result["second_dead_after_close"] = dead(second_pid)
        print("RESULT " + json.dumps(result), flush=True)
        os._exit(0)

    asyncio.run(main())
    """
)


@needs_fakenect
@pytest.mark.slow
@pytest.mark.parametrize(
    ("how", "hangs"),
    [
        # SIGSTOP: the child neither delivers nor beats — as when it hangs inside libfreenect.
        ("sigstop", 1),
        # The recording stops for 60 s after its 5th frame: fakenect blocks inside sync_get_depth
        # (the real binding, the real library), the child's heartbeat stops, and only a new capture
        # process (which replays the recording from its start) brings frames back within the test.
        ("gap", 1),
        # A crash inside libfreenect: the child is gone, started again (not a hang).
        ("sigkill", 0),
    ],
)
def test_a_hung_or_dead_capture_process_is_replaced_and_frames_resume(
    tmp_path: Path, freenect_ok: None, how: str, hangs: int
) -> None:
    times = [i / 5 for i in range(5)] + [61.0 + i / 5 for i in range(5)] if how == "gap" else [i / 5 for i in range(40)]
    write_recording(tmp_path / "rec", ball_frames(len(times)), times_s=times)
    result = run_camera(tmp_path / "rec", how, script=HANG_SCRIPT)
    assert "no frame from the Kinect" in result["fault"], result
    assert 0.3 <= result["fault_after_s"] < 3.0  # the wheels stop on this fault (the daemon's path)
    info = result["info"]
    assert info["capture_hangs"] == hangs and info["capture_restarts"] == 1
    assert info["status"] == "streaming" and info["fault"] == ""
    assert info["capture_pid"] != result["first_pid"] and result["first_dead"]
    assert result["second_dead_after_close"]
    seqs = result["seqs"]
    assert seqs == sorted(set(seqs)) and seqs[0] == 0  # seq keeps counting across the restart
    assert result["resumed_after_s"] < 20.0
    if how == "sigkill":
        assert "exited (signal SIGKILL)" in result["fault"] + result.get("later_fault", "")


@needs_fakenect
def test_the_capture_process_dies_with_the_daemon(tmp_path: Path, freenect_ok: None) -> None:
    """A daemon that dies without closing the camera leaves no capture process holding the Kinect."""
    import time

    write_recording(tmp_path / "rec", ball_frames(40), rate_hz=5.0)
    pid = run_camera(tmp_path / "rec", "orphan", script=HANG_SCRIPT)["first_pid"]
    deadline = time.monotonic() + 5.0
    while True:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except FileNotFoundError:
            break
        if state == "Z":
            break
        assert time.monotonic() < deadline, f"capture process {pid} outlived its daemon (state {state})"
        time.sleep(0.05)
