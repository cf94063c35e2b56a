"""Review finding: states from ids outside the fleet were recorded per sender before the membership
check, so random ids grew the inbox's table without bound."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from qbotd.config.fleet import load_fleet_config
from qbotd.mesh.node import MeshNode
from qbotd.mesh.schema import STATE_TOPIC, VERSION, State, encode


def _state(robot_id: str, seq: int, stamp_s: float) -> State:
    return State(VERSION, robot_id, 7, seq, stamp_s, "world", 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, "encircle")


def test_states_from_non_members_leave_no_per_sender_record(tmp_path: Path, mesh_tools: Any) -> None:
    fleet = load_fleet_config(mesh_tools.write_fleet(tmp_path, ["qbot1", "qbot2"], security="plain"))
    node = MeshNode("qbot1", fleet)
    for i in range(500):
        assert node.handle_state_frames([STATE_TOPIC, encode(_state(f"x{i}", 1, 1.0))], 1.0) is None
    assert node.inbox.dropped["unexpected"] == 500
    assert len(node.inbox._senders) == 0
    assert node.handle_state_frames([STATE_TOPIC, encode(_state("qbot2", 1, 1.0))], 1.0) is not None
