"""A latest-frame ring in shared memory: one writer process, one reader process, no queue.

The Kinect capture child (:mod:`qbotd.drivers.qbot2.kinect_child`) writes RGB-D frames here and
the daemon reads the newest one; a frame the reader did not take is overwritten, so memory never
grows and the reader never sees a backlog.  The memory is an anonymous ``memfd`` mapped by both
processes (the file descriptor is inherited by the child), so nothing is left in ``/dev/shm``
when either process dies, however it dies.

Layout (little-endian): a header, then ``SLOTS`` slots.  The header holds ``latest`` (the seq of
the newest complete frame, -1 before the first), ``heartbeat_ns`` (the writer's
``CLOCK_MONOTONIC`` at its last sign of life: the reader tells a writer stuck inside a call from
one that is alive), the writer's ``state`` and a short UTF-8 ``message`` (why it is not
streaming).  Each slot is a seqlock: ``begin`` = seq, the pixels, ``stamp_ns``, ``end`` = seq.
The reader copies a slot and keeps the copy only if ``begin`` and ``end`` both still equal the seq
it wanted, so a slot overwritten while being copied (the writer lapped the ring) is never
returned torn.  The writer publishes each frame's seq through a pipe after writing the slot as
well; the reader reads a slot only after that pipe said so, and the two system calls order the
memory accesses between the processes.
"""

from __future__ import annotations

import mmap
import os
import struct
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

MAGIC = 0x51424B31  # "QBK1"
SLOTS = 3
"""Three slots: the writer fills one while the reader may still copy the previous two."""
MESSAGE_BYTES = 512
_HEADER = struct.Struct("<IIIIqQII")  # magic, version, width, height, latest, heartbeat_ns, state, message length
_HEADER_BYTES = 64  # _HEADER.size rounded up; the message follows
_SLOT_HEADER = struct.Struct("<qqQ")  # begin, end, stamp_ns
_VERSION = 1

STARTING, OPENING, STREAMING, FAULT, FAILED = 0, 1, 2, 3, 4
"""Writer states: launched (importing the binding), binding loaded and opening the device, frames
flowing, retrying the device (message says why), given up (message says why; the writer exits)."""


@dataclass(frozen=True, slots=True)
class RingFrame:
    rgb: npt.NDArray[np.uint8]
    depth_mm: npt.NDArray[np.uint16]
    stamp_s: float
    """``CLOCK_MONOTONIC`` when the writer received the frame (the same clock in both processes)."""
    seq: int
    """The writer's frame counter (restarts at 0 with a new writer)."""


def ring_bytes(width_px: int, height_px: int) -> int:
    """The size of a ring for frames of ``width_px`` × ``height_px``."""
    return _HEADER_BYTES + MESSAGE_BYTES + SLOTS * _slot_bytes(width_px, height_px)


def _slot_bytes(width_px: int, height_px: int) -> int:
    return _SLOT_HEADER.size + width_px * height_px * (3 + 2)


class FrameRing:
    """One mapping of the ring; :meth:`create` makes a new one, :meth:`attach` maps an inherited one."""

    def __init__(self, fd: int, width_px: int, height_px: int, *, owner: bool) -> None:
        self.fd = fd
        self.width_px = width_px
        self.height_px = height_px
        self.size = ring_bytes(width_px, height_px)
        self._owner = owner
        self._mm = mmap.mmap(fd, self.size)
        self._slots: list[tuple[int, npt.NDArray[np.uint8], npt.NDArray[np.uint16]]] = []
        for slot in range(SLOTS):
            off = _HEADER_BYTES + MESSAGE_BYTES + slot * _slot_bytes(width_px, height_px)
            data = off + _SLOT_HEADER.size
            rgb: npt.NDArray[np.uint8] = np.ndarray((height_px, width_px, 3), np.uint8, self._mm, data)
            depth: npt.NDArray[np.uint16] = np.ndarray((height_px, width_px), "<u2", self._mm, data + rgb.nbytes)
            self._slots.append((off, rgb, depth))

    @classmethod
    def create(cls, width_px: int, height_px: int) -> FrameRing:
        """A new, zeroed ring (``fd`` is inheritable: pass it to the writer with ``pass_fds``)."""
        fd = os.memfd_create("qbotd-kinect", 0)
        os.ftruncate(fd, ring_bytes(width_px, height_px))
        ring = cls(fd, width_px, height_px, owner=True)
        _HEADER.pack_into(ring._mm, 0, MAGIC, _VERSION, width_px, height_px, -1, 0, STARTING, 0)
        ring.reset()
        return ring

    @classmethod
    def attach(cls, fd: int) -> FrameRing:
        """Map a ring created by another process; ``ValueError`` when ``fd`` holds none."""
        head = os.pread(fd, _HEADER.size, 0)
        if len(head) < _HEADER.size:
            raise ValueError(f"fd {fd}: not a frame ring (only {len(head)} bytes)")
        magic, version, width, height, *_ = _HEADER.unpack(head)
        if magic != MAGIC or version != _VERSION:
            raise ValueError(f"fd {fd}: not a frame ring of version {_VERSION} (magic {magic:#x}, version {version})")
        if os.fstat(fd).st_size < ring_bytes(width, height):
            raise ValueError(f"fd {fd}: frame ring truncated")
        return cls(fd, width, height, owner=False)

    def close(self) -> None:
        self._slots.clear()
        self._mm.close()
        if self._owner:
            os.close(self.fd)

    def reset(self) -> None:
        """Forget the previous writer's frames and state (before a new writer starts)."""
        self._set_header(latest=-1, heartbeat_ns=0, state=STARTING, message="")
        for off, _, _ in self._slots:
            _SLOT_HEADER.pack_into(self._mm, off, -1, -1, 0)

    # ------------------------------------------------------------------ header

    def _header(self) -> tuple[Any, ...]:
        return _HEADER.unpack_from(self._mm, 0)

    def _set_header(self, **fields: Any) -> None:
        magic, version, width, height, latest, heartbeat_ns, state, length = self._header()
        if "message" in fields:
            encoded = fields.pop("message").encode("utf-8", "replace")[:MESSAGE_BYTES]
            self._mm[_HEADER_BYTES : _HEADER_BYTES + len(encoded)] = encoded
            length = len(encoded)
        _HEADER.pack_into(
            self._mm, 0, magic, version, width, height, fields.get("latest", latest),
            fields.get("heartbeat_ns", heartbeat_ns), fields.get("state", state), length,
        )

    @property
    def latest(self) -> int:
        """The seq of the newest complete frame, -1 before the first."""
        return int(self._header()[4])

    @property
    def heartbeat_s(self) -> float | None:
        """The writer's last sign of life (``CLOCK_MONOTONIC`` seconds), ``None`` before any."""
        ns = int(self._header()[5])
        return ns / 1e9 if ns else None

    @property
    def state(self) -> int:
        return int(self._header()[6])

    @property
    def message(self) -> str:
        length = min(int(self._header()[7]), MESSAGE_BYTES)
        return bytes(self._mm[_HEADER_BYTES : _HEADER_BYTES + length]).decode("utf-8", "replace")

    # ------------------------------------------------------------------ writer side

    def beat(self) -> None:
        """A sign of life: the writer is not stuck inside a call."""
        self._set_header(heartbeat_ns=time.monotonic_ns())

    def set_state(self, state: int, message: str = "") -> None:
        self._set_header(state=state, message=message, heartbeat_ns=time.monotonic_ns())

    def write(self, seq: int, rgb: npt.NDArray[np.uint8], depth_mm: npt.NDArray[np.uint16], stamp_s: float) -> None:
        """Write frame ``seq`` into its slot and make it the latest (the writer then rings the pipe)."""
        off, rgb_view, depth_view = self._slots[seq % SLOTS]
        if rgb.shape != rgb_view.shape or depth_mm.shape != depth_view.shape:
            raise ValueError(f"frame of {rgb.shape}/{depth_mm.shape}, ring holds {self.width_px}×{self.height_px}")
        _SLOT_HEADER.pack_into(self._mm, off, seq, -1, 0)  # a reader of the old frame now sees it torn
        np.copyto(rgb_view, rgb, casting="unsafe")
        np.copyto(depth_view, depth_mm, casting="unsafe")
        _SLOT_HEADER.pack_into(self._mm, off, seq, seq, int(stamp_s * 1e9))
        self._set_header(latest=seq, state=STREAMING, message="", heartbeat_ns=time.monotonic_ns())

    # ------------------------------------------------------------------ reader side

    def read(self, seq: int) -> RingFrame | None:
        """A copy of frame ``seq``; ``None`` when its slot holds another frame (overwritten)."""
        off, rgb_view, depth_view = self._slots[seq % SLOTS]
        begin, end, stamp_ns = _SLOT_HEADER.unpack_from(self._mm, off)
        if begin != seq or end != seq:
            return None
        rgb = rgb_view.copy()
        depth = depth_view.astype(np.uint16, copy=True)
        begin_after, end_after, _ = _SLOT_HEADER.unpack_from(self._mm, off)
        if begin_after != seq or end_after != seq:
            return None  # the writer lapped the ring while we copied
        return RingFrame(rgb, depth, stamp_ns / 1e9, seq)
