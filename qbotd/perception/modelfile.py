"""The learned detector's model file: one versioned, checksummed file shipped in the package.

Layout (``FORMAT_VERSION`` 1)::

    b"QBOTDVM\\n"                       8 bytes of magic
    header length                      uint32, little-endian
    header                             UTF-8 JSON: format_version, name, patch_px, context,
                                       threshold, table_bits, sections {name: [offset, length]},
                                       payload_sha256, training (data, command, metrics)
    payload                            the sections back to back:
                                       "ball", "background": float32 colour distributions
                                       (``colortable.BINS`` each); "onnx": the verifier network

Everything that can be wrong with the file — missing, unreadable, not a model file, another
format version, truncated, a corrupted payload — raises :class:`ModelFileError` (a
``ConfigError``) with one line naming the file and what is wrong; the daemon's startup check and
``qbotd config check`` print it and the wheels never move.
"""

from __future__ import annotations

import hashlib
import json
import struct
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from qbotd.core.errors import ConfigError
from qbotd.perception.colortable import BINS, TABLE_BITS

MAGIC = b"QBOTDVM\n"
FORMAT_VERSION = 1
SHIPPED_NAME = "ball-verifier-v1.qbm"
MAX_HEADER_BYTES = 1 << 20


class ModelFileError(ConfigError):
    """The model file cannot be used (one line: the file and what is wrong)."""


@dataclass(frozen=True, slots=True)
class VerifierModel:
    """A loaded model file (module doc)."""

    ball: npt.NDArray[np.float64]
    background: npt.NDArray[np.float64]
    onnx: bytes
    patch_px: int
    context: float
    threshold: float
    name: str = "ball-verifier"
    training: dict[str, Any] = field(default_factory=dict)
    sha256: str = ""
    source: str = ""


def shipped_model_path() -> Path:
    """The model file inside the installed package."""
    return Path(str(resources.files("qbotd.perception.models").joinpath(SHIPPED_NAME)))


def save_model(model: VerifierModel, path: Path) -> str:
    """Write ``model`` to ``path`` (atomically); returns the file's sha256."""
    sections = {
        "ball": model.ball.astype(np.float32).tobytes(),
        "background": model.background.astype(np.float32).tobytes(),
        "onnx": model.onnx,
    }
    offsets: dict[str, list[int]] = {}
    at = 0
    for name, data in sections.items():
        offsets[name] = [at, len(data)]
        at += len(data)
    payload = b"".join(sections.values())
    header = {
        "format_version": FORMAT_VERSION,
        "name": model.name,
        "patch_px": model.patch_px,
        "context": model.context,
        "threshold": model.threshold,
        "table_bits": TABLE_BITS,
        "sections": offsets,
        "payload_sha256": hashlib.sha256(payload).hexdigest(),
        "training": model.training,
    }
    raw = json.dumps(header, sort_keys=True).encode("utf-8")
    blob = MAGIC + struct.pack("<I", len(raw)) + raw + payload
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(blob)
    tmp.replace(path)
    return hashlib.sha256(blob).hexdigest()


def load_model(path: Path | None = None) -> VerifierModel:
    """Read and check a model file (default: the shipped one); ``ModelFileError`` if unusable."""
    path = shipped_model_path() if path is None else path
    try:
        blob = path.read_bytes()
    except FileNotFoundError:
        raise ModelFileError(f"{path}: detector model file not found") from None
    except OSError as exc:
        raise ModelFileError(f"{path}: cannot read the detector model file: {exc.strerror}") from None
    if not blob.startswith(MAGIC):
        raise ModelFileError(f"{path}: not a qbotd detector model file (bad magic bytes)")
    if len(blob) < len(MAGIC) + 4:
        raise ModelFileError(f"{path}: detector model file truncated (no header)")
    (size,) = struct.unpack_from("<I", blob, len(MAGIC))
    start = len(MAGIC) + 4
    if size > MAX_HEADER_BYTES or start + size > len(blob):
        raise ModelFileError(f"{path}: detector model file truncated (header of {size} bytes, file of {len(blob)})")
    try:
        header = json.loads(blob[start : start + size].decode("utf-8"))
        version = header["format_version"]
    except (ValueError, KeyError, TypeError):
        raise ModelFileError(f"{path}: detector model file header is not valid JSON with a format_version") from None
    if version != FORMAT_VERSION:
        raise ModelFileError(
            f"{path}: detector model format version {version!r}, this qbotd reads version {FORMAT_VERSION} "
            "(rebuild it with `qbotd vision train`)"
        )
    payload = blob[start + size :]
    try:
        sections = {k: (int(v[0]), int(v[1])) for k, v in header["sections"].items()}
        expected = int(sum(n for _, n in sections.values()))
        digest = str(header["payload_sha256"])
        patch_px, context, threshold = int(header["patch_px"]), float(header["context"]), float(header["threshold"])
        bits = int(header["table_bits"])
    except (KeyError, TypeError, ValueError, IndexError):
        raise ModelFileError(f"{path}: detector model file header lacks sections, checksum or patch geometry") from None
    if len(payload) < expected:
        raise ModelFileError(f"{path}: detector model file truncated ({len(payload)} of {expected} payload bytes)")
    if len(payload) > expected:
        raise ModelFileError(f"{path}: detector model file has {len(payload) - expected} bytes after its payload")
    if hashlib.sha256(payload).hexdigest() != digest:
        raise ModelFileError(f"{path}: detector model file corrupted (payload checksum mismatch)")
    if bits != TABLE_BITS or set(sections) != {"ball", "background", "onnx"}:
        raise ModelFileError(f"{path}: detector model file has table_bits {bits} or sections {sorted(sections)}, expected {TABLE_BITS} and ball/background/onnx")

    def section(name: str) -> bytes:
        at, n = sections[name]
        return payload[at : at + n]

    ball = np.frombuffer(section("ball"), np.float32).astype(np.float64)
    background = np.frombuffer(section("background"), np.float32).astype(np.float64)
    if ball.size != BINS or background.size != BINS:
        raise ModelFileError(f"{path}: detector model file colour tables have {ball.size}/{background.size} bins, expected {BINS}")
    return VerifierModel(
        ball, background, section("onnx"), patch_px, context, threshold,
        name=str(header.get("name", "")), training=dict(header.get("training", {})),
        sha256=hashlib.sha256(blob).hexdigest(), source=str(path),
    )
