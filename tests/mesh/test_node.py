"""The mesh node at its edges: ``run`` is all or nothing (a loop that fails takes the others down
with it), and a command the schema cannot carry is refused before it is sent."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

from qbotd.config.fleet import load_fleet_config
from qbotd.mesh.node import MeshNode
from qbotd.testing.mesh import write_fleet


async def test_a_failing_loop_cancels_the_others_and_is_raised(tmp_path: Path) -> None:
    fleet = load_fleet_config(write_fleet(tmp_path, ["qbot1", "qbot2"]))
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


def test_fleet_mode_refuses_a_mode_name_the_schema_cannot_carry(tmp_path: Path) -> None:
    """A mode name over 32 characters would be dropped by the receiver as malformed, and the
    operator would see "no answer" after the timeout: it is refused before anything is sent."""
    from qbotd.testing.cli import run_qbotd

    fleet = write_fleet(tmp_path, ["qbot1", "qbot2"], security="plain")
    out = run_qbotd(["fleet", "mode", "qbot2", "x" * 33, "--fleet", str(fleet), "--as", "qbot1", "--timeout", "5"])
    assert out.returncode == 2, out.stdout + out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "longer than 32 characters" in lines[0] and "no answer" not in lines[0]
