"""The Foxglove Parameters panel: a real WebSocket client (RFC 6455, independent of the SDK's
server) lists the daemon's parameters and sets one; the next control tick runs on it."""

from __future__ import annotations

import asyncio
import json
import time
from pathlib import Path
from typing import Any

import pytest

from qbotd.daemon.app import DaemonOptions
from qbotd.telemetry.bridge import ImageSettings
from qbotd.telemetry.foxglove_live import FoxgloveLive
from qbotd.testing.daemon import HIDDEN_BALL as HIDDEN
from qbotd.testing.daemon import robot_config, start_daemon, write_scenario
from qbotd.testing.websocket import WsClient


def _reply(client: WsClient, op: str, request_id: str, timeout_s: float = 5.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        opcode, payload = client.recv()
        if opcode == 1:
            msg = json.loads(payload)
            if msg.get("op") == op and msg.get("id") == request_id:
                return msg
    raise AssertionError(f"no {op} reply")


async def test_a_foxglove_client_sets_a_parameter_and_the_next_tick_uses_it(tmp_path: Path) -> None:
    live = FoxgloveLive("127.0.0.1", 0, images=ImageSettings(rate_hz=0.0))
    config = robot_config(write_scenario(tmp_path, HIDDEN))
    h = await start_daemon(config, sink=live, options=DaemonOptions(vision_inline=True, serve_socket=False))
    loop = asyncio.get_running_loop()
    client: WsClient | None = None
    try:
        await h.wait_mode("detection", 20.0)
        await h.wait_for(lambda: abs(h.daemon.last_command.angular_radps - 1.0) < 1e-9, 10.0)
        client = await loop.run_in_executor(None, WsClient, "127.0.0.1", live.port)
        c = client
        info = await loop.run_in_executor(None, _reply_any, c, "serverInfo")
        assert "parameters" in info["capabilities"]
        c.send_json({"op": "getParameters", "parameterNames": [], "id": "all"})
        listed = await loop.run_in_executor(None, _reply, c, "parameterValues", "all")
        by_name = {p["name"]: p["value"] for p in listed["parameters"]}
        assert by_name["control.search_rate_radps"] == 1.0 and by_name["vision.hsv_lower"] == [20.0, 100.0, 40.0]
        # a bad value is refused: the reply carries the unchanged value
        c.send_json({"op": "setParameters", "parameters": [{"name": "control.k_v", "value": -3.0}], "id": "bad"})
        bad = await loop.run_in_executor(None, _reply, c, "parameterValues", "bad")
        assert bad["parameters"] == [{"name": "control.k_v", "value": 1.2, "type": "float64"}]
        c.send_json({"op": "setParameters", "parameters": [{"name": "control.search_rate_radps", "value": 0.5}], "id": "set"})
        done = await loop.run_in_executor(None, _reply, c, "parameterValues", "set")
        assert done["parameters"][0]["value"] == 0.5
        await h.wait_for(lambda: h.daemon.config.control.search_rate_radps == 0.5, 5.0, step_s=0.002)
        ticks = h.daemon.loop.stats.ticks
        await h.wait_for(lambda: h.daemon.loop.stats.ticks >= ticks + 1, 2.0, step_s=0.002)
        assert h.daemon.mode == "detection"
        assert h.daemon.last_command.angular_radps == pytest.approx(0.5)
        assert h.daemon.params.refused == 1 and h.daemon.params.applied == 1
    finally:
        if client is not None:
            client.close()
        await h.stop()
        live.close()


def _reply_any(client: WsClient, op: str) -> dict[str, Any]:
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        opcode, payload = client.recv()
        if opcode == 1 and json.loads(payload).get("op") == op:
            return dict(json.loads(payload))
    raise AssertionError(f"no {op}")
