"""``qbotd fleet status``: every peer's id, mode, last-seen age and pose, heard on the mesh.

It listens to the mesh itself (no daemon needed on this machine): it subscribes to every robot's
PUB socket for ``--listen`` seconds with a fleet key (``--as ID``: that robot's secret key from
``mesh.keys_dir``; default the first robot whose secret key is readable), then prints what it
heard.  A robot that stays silent is listed as ``lost`` (never heard).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from qbotd.cli.common import CliError, positive_float, print_json
from qbotd.config.fleet import FleetConfig


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser("fleet", help="look at the fleet's mesh")
    fleet_sub = p.add_subparsers(dest="fleet_command", metavar="ACTION", parser_class=type(p))
    fleet_sub.required = True
    s = fleet_sub.add_parser("status", help="every peer's id, mode, last-seen age and pose")
    s.add_argument("--fleet", type=Path, default=None, help="fleet.toml (default: config/fleet.toml)")
    s.add_argument("--as", dest="identity", default="", metavar="ID", help="whose CURVE key to listen with")
    s.add_argument("--listen", type=positive_float, default=1.5, metavar="S", help="how long to listen (default 1.5 s)")
    s.add_argument("--json", action="store_true")
    s.set_defaults(handler=status_command)


def _identity(fleet: FleetConfig, keys_dir: Path, wanted: str) -> str:
    ids: list[str] = [m.id for m in fleet.robots]
    if wanted:
        if wanted not in ids:
            raise CliError(f"--as {wanted}: not in the fleet (robots: {', '.join(ids)})", exit_code=2)
        return wanted
    if fleet.mesh.security == "plain":
        return ids[0]
    for rid in ids:
        if (keys_dir / f"{rid}.key_secret").is_file():
            return rid
    raise CliError(f"no secret key in {keys_dir} for any robot (run `qbotd keys generate`)")


def status_command(args: argparse.Namespace) -> int:
    import asyncio

    from qbotd.config.fleet import load_fleet_config
    from qbotd.config.robot import DEFAULT_CONFIG_DIR
    from qbotd.mesh.keys import resolve_keys_dir
    from qbotd.mesh.node import MeshNode

    import sys

    from qbotd.logsetup import configure

    configure("fleet-status", "warning", stream=sys.stderr)  # stdout is for the answer
    path = args.fleet or DEFAULT_CONFIG_DIR / "fleet.toml"
    fleet = load_fleet_config(path)
    if not fleet.robots:
        raise CliError(f"{path}: no [[robots]]")
    keys_dir = resolve_keys_dir(Path(path), fleet)
    identity = _identity(fleet, keys_dir, args.identity)

    async def listen() -> dict[str, Any]:
        node = MeshNode(identity, fleet, keys_dir=keys_dir, listen_only=True)
        await node.start()
        task = asyncio.create_task(node.run())
        try:
            await asyncio.sleep(args.listen)
        finally:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
            now = node.now()
            rows = node.peers.snapshot(now)
            dropped = dict(node.inbox.dropped)
            await node.stop()
        heard = {r["id"] for r in rows}
        for m in fleet.robots:
            if m.id not in heard:
                rows.append({"id": m.id, "alive": False, "mode": None, "age_s": math.inf, "pose": None, "seq": None})
        rows.sort(key=lambda r: str(r["id"]))
        return {"listened_s": args.listen, "as": identity, "security": fleet.mesh.security,
                "peers": rows, "dropped": dropped}

    result = asyncio.run(listen())
    if args.json:
        print_json(result)
        return 0
    print(f"{'id':<10} {'state':<6} {'mode':<14} {'age_s':>6}  pose (x_m, y_m, theta_deg)")
    for r in result["peers"]:
        pose = r["pose"]
        where = "-" if pose is None else f"({pose['x_m']:+.2f}, {pose['y_m']:+.2f}, {math.degrees(pose['theta_rad']):+.0f})"
        state = "alive" if r["alive"] else "lost"
        age = "-" if not math.isfinite(r["age_s"]) else f"{r['age_s']:.2f}"
        print(f"{r['id']:<10} {state:<6} {str(r['mode'] or '-'):<14} {age:>6}  {where}")
    return 0
