"""``MeshNode.run`` is all or nothing: a loop that fails takes the others down with it."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import pytest

from qbotd.config.fleet import load_fleet_config
from qbotd.mesh.node import MeshNode


async def test_a_failing_loop_cancels_the_others_and_is_raised(tmp_path: Path, mesh_tools: Any) -> None:
    fleet = load_fleet_config(mesh_tools.write_fleet(tmp_path, ["qbot1", "qbot2"]))
    node = MeshNode("qbot1", fleet, keys_dir=tmp_path / "keys")
    await node.start()

    async def broken_sweep() -> None:
        await asyncio.sleep(0.2)
        raise RuntimeError("sweep bug")

    node._sweep = broken_sweep  # type: ignore[method-assign]
    try:
        with pytest.raises(ExceptionGroup) as caught:
            await asyncio.wait_for(node.run(), 10.0)
        assert caught.group_contains(RuntimeError, match="sweep bug")
        # Nothing of the node is left running: publishing on while no longer receiving or
        # sweeping would tell peers a half-dead robot is alive.
        leftover = [t.get_name() for t in asyncio.all_tasks() if t.get_name().startswith("mesh-")]
        assert leftover == []
        published = node.stats.published
        await asyncio.sleep(0.3)
        assert node.stats.published == published
    finally:
        await node.stop()
