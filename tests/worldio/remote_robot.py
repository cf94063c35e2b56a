"""A robot process for the shared-world tests: ``python remote_robot.py ENDPOINT NAME V SECONDS``.

Joins the world through a real FakeDriver in remote mode, drives straight at V m/s for SECONDS
(re-commanding at 20 Hz like a control loop), stops, then prints one JSON line with its odometry
and the robots its camera's scene contains.  It keeps answering "see" lines on stdin with fresh
scenes until stdin closes, so the parent can ask what it sees after the parent moved.
"""

from __future__ import annotations

import asyncio
import json
import sys

from qbotd.config import load_robot_config
from qbotd.drivers.fake.driver import FakeDriver
from qbotd.worldio.client import WorldClient


async def main(endpoint: str, name: str, speed: float, seconds: float) -> None:
    config = load_robot_config(None, [("robot.id", name), ("fake.world_endpoint", endpoint), ("camera.kind", "none")])
    driver = FakeDriver(config)
    await driver.start()
    loop = asyncio.get_running_loop()
    end = loop.time() + seconds
    while loop.time() < end:
        await driver.base.set_velocity(speed, 0.0)
        await asyncio.sleep(0.05)
    await driver.base.stop()
    client = WorldClient(endpoint)

    async def report() -> None:
        state = await client.state(name, scene=True)
        assert state.scene is not None
        odom = await driver.base.read_odometry()
        print(json.dumps({
            "name": name,
            "odometry": odom.pose.as_dict(),
            "world_t_s": state.world_t_s,
            "seen": {c.name: [c.x_m, c.y_m] for c in state.scene.cylinders},
        }), flush=True)

    await report()
    reader = asyncio.StreamReader()
    await loop.connect_read_pipe(lambda: asyncio.StreamReaderProtocol(reader), sys.stdin)
    while line := await reader.readline():
        if line.strip() == b"see":
            await report()
    client.close()
    await driver.close()


if __name__ == "__main__":
    asyncio.run(main(sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])))
