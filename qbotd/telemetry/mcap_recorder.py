"""Record a run to MCAP files: chunked, zstd-compressed, size-capped, readable after a crash.

Layout: foxglove-sdk's MCAP writer on this sink's own context.  Chunks are closed and flushed to
disk at least every ``flush_interval_s`` (wall clock), so a killed process loses at most that
much; a clean :meth:`close` writes the summary section (statistics, chunk and message indexes).
When a file would exceed ``max_bytes`` the recorder either rotates to ``<stem>-001.mcap``,
``<stem>-002.mcap``, … (``on_full="rotate"``) or stops writing and counts what it drops
(``on_full="stop"``).  Every file starts with a ``qbotd`` metadata record (robot id, encirclement
radius, image format, part number) that ``qbotd plot``/``replay`` read.

A full disk never crashes anything nor loses the footer silently.  Next to the file a small
reserve file holds room for the summary; before each message the free space is checked, and once
it falls below a chunk plus that reserve the reserve is released, the file is closed properly
(summary written: the standard reader accepts it) and recording stops (``stats().disk_full``, in
the daemon's status).  If a write fails anyway (another process filled the disk between two
checks), the writer is poisoned — foxglove's MCAP writer refuses every later write — so the file
keeps no summary: that is reported in ``stats().summary_missing`` (``mcap recover`` rebuilds such
a file from its complete chunks), never a traceback.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import foxglove
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

from qbotd import __version__
from qbotd.core.errors import QbotdError
from qbotd.telemetry.bridge import ImageSettings, ThreadedFoxgloveSink

OnFull = Literal["rotate", "stop"]
SUMMARY_RESERVE_BYTES = 64 * 1024
"""Room kept below ``max_bytes`` for the summary section and the last chunk's framing."""
MIN_MAX_BYTES = 256 * 1024


class RecorderError(QbotdError):
    """The recording cannot be started (path exists, directory not writable, bad limits)."""


def part_path(first: Path, part: int) -> Path:
    """``run.mcap`` → ``run.mcap``, ``run-001.mcap``, ``run-002.mcap``, …"""
    return first if part == 0 else first.with_name(f"{first.stem}-{part:03d}{first.suffix}")


class McapRecorder(ThreadedFoxgloveSink):
    """A ``TelemetrySink`` writing MCAP (see module doc).  ``path`` is the first file's path."""

    def __init__(
        self,
        path: Path,
        *,
        max_bytes: int = 512 * 1024 * 1024,
        on_full: OnFull = "rotate",
        images: ImageSettings = ImageSettings(),
        flush_interval_s: float = 1.0,
        chunk_size: int = 1024 * 1024,
        metadata: Mapping[str, str] | None = None,
        encircle_radius_m: float | None = None,
        queue_size: int = 10_000,
        poll_s: float = 0.02,
    ) -> None:
        if max_bytes < MIN_MAX_BYTES:
            raise RecorderError(f"record size cap must be at least {MIN_MAX_BYTES // 1024} KiB, got {max_bytes} bytes")
        super().__init__(name=path.stem, images=images, encircle_radius_m=encircle_radius_m, queue_size=queue_size, poll_s=poll_s)
        self.first_path = path
        self.max_bytes = max_bytes
        self.on_full = on_full
        self.flush_interval_s = flush_interval_s
        self._chunk_size = chunk_size
        self._metadata = {
            "qbotd_version": __version__,
            "image_format": images.format,
            "image_rate_hz": str(images.rate_hz),
            **({"encircle_radius_m": str(encircle_radius_m)} if encircle_radius_m else {}),
            **dict(metadata or {}),
        }
        self._part = 0
        self._reserve: Path | None = None
        self._reserve_bytes = SUMMARY_RESERVE_BYTES + chunk_size
        self._writer: Any = None
        self._full = False
        self._on_disk = 0
        self._unflushed = 0
        self._last_flush = time.monotonic()
        self._open(path)
        self._start()

    @property
    def current_path(self) -> Path:
        return part_path(self.first_path, self._part)

    def _open(self, path: Path) -> None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._hold_reserve(path)
            self._writer = foxglove.open_mcap(
                path,
                context=self.context,
                writer_options=MCAPWriteOptions(
                    compression=MCAPCompression.Zstd, chunk_size=self._chunk_size, profile="qbotd",
                    compression_threads=0,
                ),
            )
            self._writer.write_metadata("qbotd", {**self._metadata, "part": str(self._part)})
        except (OSError, RuntimeError, ValueError) as exc:
            raise RecorderError(f"cannot record to {path}: {exc}") from None
        self._on_disk = self._file_size()
        self._unflushed = 0
        with self._stats_lock:
            self._stats.files.append(str(path))

    def _hold_reserve(self, path: Path) -> None:
        """Claim room for this file's summary in a hidden file beside it (released to close it on
        a full disk)."""
        self._release_reserve()
        reserve = path.with_name(f".{path.name}.reserve")
        fd = os.open(reserve, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o600)
        try:
            os.posix_fallocate(fd, 0, self._reserve_bytes)
        except OSError:
            os.close(fd)
            reserve.unlink(missing_ok=True)
            raise
        os.close(fd)
        self._reserve = reserve

    def _release_reserve(self) -> None:
        if self._reserve is not None:
            self._reserve.unlink(missing_ok=True)
            self._reserve = None

    def _disk_nearly_full(self) -> bool:
        try:
            st = os.statvfs(self.current_path.parent)
        except OSError:
            return False
        return st.f_bavail * st.f_frsize < self._chunk_size + SUMMARY_RESERVE_BYTES

    def _stop_full(self) -> None:
        """The disk is (nearly) full: free the reserve, close the file with its summary, stop."""
        self._release_reserve()
        writer, self._writer, self._full = self._writer, None, True
        with self._stats_lock:
            self._stats.disk_full = True
            self._stats.last_error = f"disk full: recording stopped, {self.current_path} closed with its summary"
        try:
            if writer is not None:
                writer.close()
        except Exception as exc:  # noqa: BLE001
            self._writer_failed(exc)

    def _writer_failed(self, exc: BaseException) -> None:
        self._release_reserve()
        self._writer, self._full = None, True
        with self._stats_lock:
            self._stats.errors += 1
            self._stats.disk_full = self._stats.disk_full or "space" in str(exc).lower() or isinstance(exc, OSError)
            self._stats.summary_missing = str(self.current_path)
            self._stats.last_error = f"recording stopped: {self.current_path} has no summary ({type(exc).__name__}: {exc})"

    def _file_size(self) -> int:
        try:
            return os.path.getsize(self.current_path)
        except OSError:
            return 0

    def _flush(self) -> None:
        try:
            self._writer.flush()
        except Exception as exc:  # noqa: BLE001 - a full disk: report, never raise into the thread
            self._writer_failed(exc)
            return
        self._on_disk = self._file_size()
        self._unflushed = 0
        self._last_flush = time.monotonic()

    def _before_log(self, size: int) -> bool:
        if self._full or self._writer is None:
            return False
        if self._disk_nearly_full():
            self._stop_full()
            return False
        limit = self.max_bytes - SUMMARY_RESERVE_BYTES
        if self._on_disk + self._unflushed + size > limit:
            self._flush()  # the chunk compresses: see how much it really takes
            if self._writer is None:
                return False
            if self._on_disk + size > limit:
                if self.on_full == "stop":
                    self._writer.close()
                    self._writer, self._full = None, True
                    return False
                self._writer.close()
                self._part += 1
                try:
                    self._open(self.current_path)
                except RecorderError as exc:
                    self._writer, self._full = None, True
                    self._count_error(str(exc))
                    return False
        self._unflushed += size
        return True

    def _tick(self) -> None:
        if self._writer is not None and self._unflushed and time.monotonic() - self._last_flush >= self.flush_interval_s:
            self._flush()

    def _close_output(self) -> None:
        writer, self._writer = self._writer, None
        try:
            if writer is not None:
                writer.close()
        except Exception as exc:  # noqa: BLE001
            self._writer_failed(exc)
        finally:
            self._release_reserve()

    def paths(self) -> list[Path]:
        """Every file written so far, first to last."""
        return [Path(p) for p in self.stats().files]
