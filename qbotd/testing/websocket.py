"""A minimal RFC 6455 client (handshake with accept-key check, masked client frames, fragmented
server frames), independent of the foxglove-sdk server it talks to: what the Foxglove app does on
the wire, for testing the live telemetry sink."""

from __future__ import annotations

import base64
import hashlib
import json
import os
import socket
import struct
from typing import Any

SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")
"""foxglove-sdk 0.30 speaks ``foxglove.sdk.v1`` (the renamed successor of ``foxglove.websocket.v1``,
same messages) and refuses a client that offers only the old name; the app offers both."""
GUID = "258EAFA5-E914-47DA-95CA-C5AB0DC85B11"


class WsClient:
    """A blocking WebSocket client: handshake (accept key checked), masked frames out,
    fragmented frames in, pings answered."""

    def __init__(self, host: str, port: int, timeout_s: float = 5.0) -> None:
        self.sock = socket.create_connection((host, port), timeout=timeout_s)
        key = base64.b64encode(os.urandom(16)).decode()
        request = (
            f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: {', '.join(SUBPROTOCOLS)}\r\n\r\n"
        )
        self.sock.sendall(request.encode())
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(1)
            assert chunk, "server closed during handshake"
            head += chunk
        lines = head.decode().split("\r\n")
        assert lines[0].split()[1] == "101", lines[0]
        headers = {k.strip().lower(): v.strip() for k, _, v in (line.partition(":") for line in lines[1:] if line)}
        expected = base64.b64encode(hashlib.sha1((key + GUID).encode()).digest()).decode()
        assert headers["sec-websocket-accept"] == expected
        assert headers["sec-websocket-protocol"] in SUBPROTOCOLS
        self.protocol = headers["sec-websocket-protocol"]

    def _exact(self, n: int) -> bytes:
        data = b""
        while len(data) < n:
            chunk = self.sock.recv(n - len(data))
            if not chunk:
                raise ConnectionError("closed")
            data += chunk
        return data

    def recv(self) -> tuple[int, bytes]:
        """(opcode, payload) of the next complete data message; answers pings."""
        parts: list[bytes] = []
        first_opcode = 0
        while True:
            b0, b1 = self._exact(2)
            opcode, fin = b0 & 0x0F, bool(b0 & 0x80)
            length = b1 & 0x7F
            if length == 126:
                length = struct.unpack(">H", self._exact(2))[0]
            elif length == 127:
                length = struct.unpack(">Q", self._exact(8))[0]
            mask = self._exact(4) if b1 & 0x80 else None
            payload = self._exact(length)
            if mask:
                payload = bytes(c ^ mask[i % 4] for i, c in enumerate(payload))
            if opcode == 0x9:
                self._send(0xA, payload)
                continue
            if opcode in (0x1, 0x2):
                first_opcode = opcode
            if opcode == 0x8:
                raise ConnectionError("server closed")
            parts.append(payload)
            if fin and opcode in (0x0, 0x1, 0x2):
                return first_opcode, b"".join(parts)

    def _send(self, opcode: int, payload: bytes) -> None:
        mask = os.urandom(4)
        n = len(payload)
        header = bytes([0x80 | opcode])
        if n < 126:
            header += bytes([0x80 | n])
        elif n < 65536:
            header += bytes([0x80 | 126]) + struct.pack(">H", n)
        else:
            header += bytes([0x80 | 127]) + struct.pack(">Q", n)
        self.sock.sendall(header + mask + bytes(c ^ mask[i % 4] for i, c in enumerate(payload)))

    def send_json(self, obj: dict[str, Any]) -> None:
        self._send(0x1, json.dumps(obj).encode())

    def close(self) -> None:
        self.sock.close()
