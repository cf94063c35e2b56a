"""The live sink serves the Foxglove WebSocket protocol: a real client on loopback connects,
sees the advertised channels and receives messages it subscribed to.

The client is a minimal RFC 6455 implementation (handshake with accept-key check, masked client
frames, fragmented server frames), independent of the foxglove-sdk server it talks to.
"""

from __future__ import annotations

import json
import socket
import struct
import time
from typing import Any

import pytest

from qbotd.telemetry.bridge import ImageSettings
from qbotd.telemetry.build import TelemetryError, build_sink
from qbotd.telemetry.foxglove_live import FoxgloveLive, LiveServerError, parse_host_port
from qbotd.telemetry.protowire import decode_pose_in_frame
from qbotd.testing.websocket import WsClient


def _until(client: WsClient, want: Any, timeout_s: float = 5.0) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        opcode, payload = client.recv()
        found = want(opcode, payload)
        if found is not None:
            return found
    pytest.fail("expected message did not arrive")


def test_client_sees_channels_and_receives_subscribed_messages() -> None:
    live = FoxgloveLive("127.0.0.1", 0, images=ImageSettings(rate_hz=0.0))
    try:
        live.record("/qbot1/pose", 1.0, {"x_m": 0.5, "y_m": -0.25, "theta_rad": 0.0})
        live.record("/qbot1/mode", 1.0, {"mode": "tracking", "previous": "detection", "cause": "seen"})
        time.sleep(0.2)  # channels exist once the writer has logged on them
        client = WsClient("127.0.0.1", live.port)
        info = _until(client, lambda op, p: json.loads(p) if op == 1 and json.loads(p)["op"] == "serverInfo" else None)
        assert "time" in info["capabilities"]
        channels: dict[str, dict[str, Any]] = {}

        def advertised(op: int, payload: bytes) -> dict[str, dict[str, Any]] | None:
            if op == 1:
                msg = json.loads(payload)
                if msg["op"] == "advertise":
                    channels.update({c["topic"]: c for c in msg["channels"]})
            wanted = {"/qbot1/pose", "/qbot1/tf", "/qbot1/mode", "/viz/scene"}
            return channels if wanted <= channels.keys() else None

        _until(client, advertised)
        assert channels["/qbot1/pose"]["schemaName"] == "foxglove.PoseInFrame"
        assert channels["/qbot1/pose"]["encoding"] == "protobuf"
        assert channels["/qbot1/mode"]["encoding"] == "json"
        assert channels["/qbot1/mode"]["schemaName"] == "qbotd.ModeChange"
        client.send_json({"op": "subscribe", "subscriptions": [
            {"id": 7, "channelId": channels["/qbot1/pose"]["id"]},
            {"id": 8, "channelId": channels["/qbot1/mode"]["id"]},
        ]})
        time.sleep(0.2)
        live.record("/qbot1/pose", 2.5, {"x_m": 1.5, "y_m": 2.0, "theta_rad": 0.3})
        live.record("/qbot1/mode", 2.6, {"mode": "encircle", "previous": "tracking", "cause": "standoff"})
        got: dict[int, tuple[int, bytes]] = {}

        def data(op: int, payload: bytes) -> dict[int, tuple[int, bytes]] | None:
            if op == 2 and payload[0] == 0x01:
                sub_id, log_time = struct.unpack_from("<IQ", payload, 1)
                got[sub_id] = (log_time, payload[13:])
            return got if {7, 8} <= got.keys() else None

        _until(client, data)
        pose = decode_pose_in_frame(got[7][1])
        assert got[7][0] == 2_500_000_000 and (pose.x_m, pose.y_m) == (1.5, 2.0)
        assert got[8][0] == 2_600_000_000 and json.loads(got[8][1])["mode"] == "encircle"
        client.close()
    finally:
        live.close()


def test_bound_to_localhost_by_default_and_address_errors() -> None:
    assert parse_host_port(None) == ("127.0.0.1", 8765)
    assert parse_host_port("") == ("127.0.0.1", 8765)
    assert parse_host_port(":9000") == ("127.0.0.1", 9000)
    assert parse_host_port("0.0.0.0:9001") == ("0.0.0.0", 9001)
    with pytest.raises(LiveServerError, match="HOST:PORT"):
        parse_host_port("localhost:http")
    with pytest.raises(LiveServerError, match="port"):
        parse_host_port("127.0.0.1:70000")
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    try:
        with pytest.raises(TelemetryError, match="cannot serve Foxglove"):
            build_sink(None, f"127.0.0.1:{busy.getsockname()[1]}", robot_id="qbot1")
    finally:
        busy.close()
