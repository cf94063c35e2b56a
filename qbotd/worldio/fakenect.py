"""Write (and read back) RGB-D recordings in libfreenect's fakenect format.

With ``LD_PRELOAD=/usr/lib/<arch>/fakenect/libfreenect.so`` and ``FAKENECT_PATH=<dir>``, the real
``freenect`` module replays such a directory as if a Kinect were plugged in, so the production
Kinect driver runs unchanged on frames of the fake world.

The format (OpenKinect ``fakenect/record.c`` and ``fakenect.c``):

- ``INDEX.txt``: one file name per line, played in order;
- names ``<t>-<seconds>-<timestamp>.<ext>`` with t = ``d`` (depth), ``r`` (RGB), ``a``
  (accelerometer); ``seconds`` (``%f``) is the wall time of the sample — playback sleeps the
  differences, so it sets the frame rate; ``timestamp`` (``%u``) is what the callback receives;
- ``d-*.pgm``: header ``P5 640 480 65535\\n`` then 640×480 uint16 in *native* (little-endian) order,
  holding raw 11-bit depth (2047 = no reading) — copied verbatim into 11-bit depth buffers;
- ``r-*.ppm``: header ``P6 640 480 255\\n`` then 640×480×3 RGB bytes;
- ``a-*.dump``: the 12-byte ``freenect_raw_tilt_state`` (3 × int16 accelerometer, int8 tilt, int32
  status).

Depth is therefore stored as raw 11-bit values converted from the given millimetres with the
first-order model of :mod:`qbotd.codecs.kinect`; Debian's fakenect (0.5.x) serves only
11-bit depth (DEPTH_REGISTERED aborts it), and the Kinect driver converts back under fakenect.
The synthetic frames are already registered, so what comes back is registered depth in mm
(quantised: ≈ 3 mm at 1 m, 12 mm at 2 m, 49 mm at 4 m).

End of a recording: Debian's fakenect (0.5.3) does not loop (newer ones do unless
``FAKENECT_LOOP=0``); the sync API then blocks and a consumer sees frames stop — but a process
that keeps running afterwards was seen to die of SIGSEGV inside libfreenect under heavy load.
Make recordings longer than the run, and use a gap in ``times_s`` to make frames stop.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import numpy.typing as npt

from qbotd.codecs.kinect import mm_to_raw, raw_to_mm

WIDTH_PX, HEIGHT_PX = 640, 480
_DEPTH_HEADER = f"P5 {WIDTH_PX} {HEIGHT_PX} 65535\n".encode()
_RGB_HEADER = f"P6 {WIDTH_PX} {HEIGHT_PX} 255\n".encode()
_TILT_STATE = struct.Struct("<hhhbxi")  # freenect_raw_tilt_state, 12 bytes on x86-64
COUNTS_PER_G = 819
KINECT_TICKS_PER_S = 60_000_000  # arbitrary but monotonic frame timestamps (32-bit, wrapping)


class _FrameLike(Protocol):
    @property
    def rgb(self) -> npt.NDArray[np.uint8]: ...

    @property
    def depth_mm(self) -> npt.NDArray[np.uint16]: ...


FrameInput = tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint16]] | _FrameLike
"""An ``(rgb, depth_mm)`` pair or anything with ``.rgb`` / ``.depth_mm`` (e.g. ``RgbdFrame``)."""


@dataclass(frozen=True, slots=True)
class RecordingInfo:
    path: Path
    frames: int
    rate_hz: float

    @property
    def duration_s(self) -> float:
        return self.frames / self.rate_hz


def _split(frame: FrameInput) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint16]]:
    if isinstance(frame, tuple):
        return frame
    return frame.rgb, frame.depth_mm


def _check(index: int, rgb: npt.NDArray[np.uint8], depth: npt.NDArray[np.uint16]) -> None:
    if rgb.shape != (HEIGHT_PX, WIDTH_PX, 3) or rgb.dtype != np.uint8:
        raise ValueError(f"frame {index}: rgb must be {HEIGHT_PX}×{WIDTH_PX}×3 uint8 (fakenect's only size), got {rgb.shape} {rgb.dtype}")
    if depth.shape != (HEIGHT_PX, WIDTH_PX) or depth.dtype != np.uint16:
        raise ValueError(f"frame {index}: depth_mm must be {HEIGHT_PX}×{WIDTH_PX} uint16, got {depth.shape} {depth.dtype}")


def write_recording(
    directory: str | os.PathLike[str],
    frames: Iterable[FrameInput],
    *,
    rate_hz: float = 30.0,
    times_s: Sequence[float] | None = None,
    start_time_s: float = 1_000_000.0,
    overwrite: bool = False,
) -> RecordingInfo:
    """Write ``frames`` (640×480 RGB uint8 + depth uint16 mm, 0 = none) as a fakenect recording.

    ``directory`` is created; an existing recording there (``INDEX.txt``) is an error unless
    ``overwrite``.  Frame i is stamped ``start_time_s + times_s[i]`` (seconds, increasing), by
    default ``i / rate_hz``; playback reproduces the spacing, so a gap in ``times_s`` is a camera
    that stops delivering for that long and then resumes.  Returns where and how much was
    written; raises ``ValueError`` on a frame of the wrong shape or bad times (nothing is left
    half-written: INDEX.txt is written last).
    """
    if not rate_hz > 0:
        raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
    if times_s is not None and any(b <= a for a, b in zip(times_s, times_s[1:])):
        raise ValueError("times_s must be strictly increasing")
    path = Path(directory)
    path.mkdir(parents=True, exist_ok=True)
    index_path = path / "INDEX.txt"
    if index_path.exists():
        if not overwrite:
            raise FileExistsError(f"{path} already holds a fakenect recording (INDEX.txt); pass overwrite=True")
        index_path.unlink()
        for old in path.glob("[adr]-*.*"):
            old.unlink()
    names: list[str] = []
    accel = _TILT_STATE.pack(0, COUNTS_PER_G, 0, 0, 0)
    count = 0
    for i, frame in enumerate(frames):
        rgb, depth = _split(frame)
        _check(i, rgb, depth)
        if times_s is not None and i >= len(times_s):
            raise ValueError(f"times_s has {len(times_s)} entries, but there are more frames")
        t = start_time_s + (times_s[i] if times_s is not None else i / rate_hz)
        stamp = int(i * KINECT_TICKS_PER_S / rate_hz) & 0xFFFFFFFF
        raw = mm_to_raw(depth).astype("<u2")
        entries = (
            (f"d-{t:f}-{stamp}.pgm", _DEPTH_HEADER + raw.tobytes()),
            (f"r-{t + 0.0005:f}-{stamp}.ppm", _RGB_HEADER + np.ascontiguousarray(rgb).tobytes()),
            (f"a-{t + 0.001:f}-{stamp}.dump", accel),
        )
        for name, data in entries:
            (path / name).write_bytes(data)
            names.append(name)
        count += 1
    index_path.write_text("".join(f"{name}\n" for name in names))
    return RecordingInfo(path, count, rate_hz)


def read_recording(directory: str | os.PathLike[str]) -> Iterator[tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint16]]]:
    """Yield ``(rgb, depth_mm)`` pairs of a recording (depth converted back from raw 11-bit)."""
    path = Path(directory)
    rgb: npt.NDArray[np.uint8] | None = None
    depth: npt.NDArray[np.uint16] | None = None
    for line in (path / "INDEX.txt").read_text().splitlines():
        if not line:
            continue
        data = (path / line).read_bytes()
        body = data[data.index(b"\n") + 1 :] if line[0] in "dr" else data
        if line[0] == "d":
            depth = raw_to_mm(np.frombuffer(body, dtype="<u2").reshape(HEIGHT_PX, WIDTH_PX).astype(np.uint16))
        elif line[0] == "r":
            rgb = np.frombuffer(body, dtype=np.uint8).reshape(HEIGHT_PX, WIDTH_PX, 3).copy()
        if rgb is not None and depth is not None:
            yield rgb, depth
            rgb = depth = None
