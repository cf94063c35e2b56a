"""Kobuki framing: ``AA 55 | LEN | PAYLOAD | CS`` (CS = XOR of LEN and every payload byte), a
payload being a run of sub-payloads ``ID | LEN | DATA``.

The stream is never split on ``AA 55`` (that pair occurs inside data): :class:`PacketParser` is a
state machine that locates a header, reads the length, waits for the body and checksum, and on any
failure drops exactly one byte and searches again, so a real packet hidden behind a false header
is still found.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import reduce
from operator import xor

HEADER = b"\xaa\x55"
MAX_PAYLOAD = 255


def checksum(body: bytes | bytearray | memoryview) -> int:
    """XOR of every byte of ``LEN | PAYLOAD``."""
    return reduce(xor, body, 0)


def frame(payload: bytes) -> bytes:
    """Wrap a payload (one or more sub-payloads) into a complete packet."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload too long: {len(payload)} bytes > {MAX_PAYLOAD}")
    body = bytes((len(payload),)) + payload
    return HEADER + body + bytes((checksum(body),))


def sub_payload(sub_id: int, data: bytes) -> bytes:
    """One ``ID | LEN | DATA`` sub-payload."""
    if not 0 <= sub_id <= 255 or len(data) > 253:
        raise ValueError(f"bad sub-payload id {sub_id} or length {len(data)}")
    return bytes((sub_id, len(data))) + data


def iter_sub_payloads(payload: bytes) -> Iterable[tuple[int, bytes]]:
    """Yield ``(id, data)`` for each sub-payload; stops at a truncated trailing one."""
    pos, end = 0, len(payload)
    while pos + 2 <= end:
        sub_id, length = payload[pos], payload[pos + 1]
        start = pos + 2
        if start + length > end:
            return
        yield sub_id, payload[start : start + length]
        pos = start + length


def sub_payloads_tile(payload: bytes | bytearray) -> bool:
    """True when the sub-payload headers cover the payload exactly (a structural sanity check)."""
    pos, end = 0, len(payload)
    while pos + 2 <= end:
        pos += 2 + payload[pos + 1]
    return pos == end


class _State(enum.Enum):
    HEADER = "header"
    LENGTH = "length"
    BODY = "body"


@dataclass(slots=True)
class ParserStats:
    """Counters for status and the link-quality log."""

    packets: int = 0
    bytes_in: int = 0
    checksum_errors: int = 0
    structure_errors: int = 0
    bytes_dropped: int = 0


class PacketParser:
    """Streaming frame finder: bytes in (any chunking), complete payloads out.

    States: HEADER (look for ``AA 55``) → LENGTH (one byte) → BODY (wait for LEN payload bytes
    plus the checksum).  A frame whose checksum fails — or, when ``validate`` is given, whose
    payload fails it — is not a frame: exactly one byte (its ``AA``) is dropped and the search
    restarts right after it, so a genuine packet that starts inside the false frame is found.
    Memory is bounded: at most one maximal frame (259 bytes) is held while waiting.  The price of
    never guessing: a false header delays the packets behind it until its LEN + 1 bytes have
    arrived (at most 256 bytes, about three feedback periods at 50 Hz).
    """

    def __init__(self, validate: Callable[[bytes], bool] | None = sub_payloads_tile) -> None:
        self._buf = bytearray()
        self._pos = 0
        self._state = _State.HEADER
        self._validate = validate
        self.stats = ParserStats()

    @property
    def pending(self) -> int:
        """Bytes held while waiting for the rest of a frame."""
        return len(self._buf) - self._pos

    def reset(self) -> None:
        """Forget any partial frame (after a reconnect)."""
        self.stats.bytes_dropped += self.pending
        self._buf.clear()
        self._pos = 0
        self._state = _State.HEADER

    def _drop_one(self) -> None:
        self._pos += 1
        self.stats.bytes_dropped += 1
        self._state = _State.HEADER

    def feed(self, data: bytes | bytearray | memoryview) -> list[bytes]:
        """Consume ``data``; return the payloads of every frame it completed, in order."""
        self.stats.bytes_in += len(data)
        buf = self._buf
        buf += data
        out: list[bytes] = []
        pos = self._pos
        while True:
            if self._state is _State.HEADER:
                found = buf.find(HEADER, pos)
                if found < 0:
                    # Keep a trailing AA: it may be the first half of a header.
                    keep = 1 if buf and buf[-1] == 0xAA else 0
                    self.stats.bytes_dropped += len(buf) - keep - pos
                    pos = len(buf) - keep
                    break
                self.stats.bytes_dropped += found - pos
                pos = found
                self._state = _State.LENGTH
            if self._state is _State.LENGTH:
                if len(buf) - pos < 3:
                    break
                self._state = _State.BODY
            length = buf[pos + 2]
            end = pos + 3 + length + 1
            if len(buf) < end:
                break
            body = buf[pos + 2 : end]
            if checksum(body) != 0:
                self.stats.checksum_errors += 1
                self._pos = pos
                self._drop_one()
                pos = self._pos
                continue
            payload = bytes(body[1:-1])
            if self._validate is not None and not self._validate(payload):
                self.stats.structure_errors += 1
                self._pos = pos
                self._drop_one()
                pos = self._pos
                continue
            out.append(payload)
            self.stats.packets += 1
            pos = end
            self._state = _State.HEADER
        if pos > 4096 or pos == len(buf):
            del buf[:pos]
            pos = 0
        self._pos = pos
        return out
