"""``qbotd fleet status`` (every peer's id, mode, last-seen age and pose, heard on the mesh) and
``qbotd fleet mode ROBOT MODE`` (a directed ``set_mode`` message over ROUTER/DEALER).

It listens to the mesh itself (no daemon needed on this machine): it subscribes to every robot's
PUB socket for ``--listen`` seconds with a fleet key (``--as ID``: that robot's secret key from
``mesh.keys_dir``; default the first robot whose secret key is readable), then prints what it
heard.  A robot that stays silent is listed as ``lost`` (never heard).  With ``[discovery]
enabled`` both commands also learn endpoints from beacons (robots not listed in ``fleet.toml``
whose ``<id>.key`` is in ``keys_dir`` included); ``status`` then listens at least one beacon
interval plus a second, and ``mode`` waits as long for the robot's beacon.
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
    s.add_argument("--fleet", type=Path, default=None, help="fleet.toml (default: $QBOTD_FLEET, /etc/qbotd/fleet.toml, the packaged fleet.toml)")
    s.add_argument("--as", dest="identity", default="", metavar="ID", help="whose CURVE key to listen with")
    s.add_argument("--listen", type=positive_float, default=1.5, metavar="S", help="how long to listen (default 1.5 s)")
    s.add_argument("--json", action="store_true")
    s.set_defaults(handler=status_command)
    m = fleet_sub.add_parser("mode", help="ask one robot to switch mode (directed message, ROUTER/DEALER)")
    m.add_argument("robot", help="robot id")
    m.add_argument("mode", help="mode name, e.g. encircle, formation, detection, stopped")
    m.add_argument("--fleet", type=Path, default=None, help="fleet.toml (default: $QBOTD_FLEET, /etc/qbotd/fleet.toml, the packaged fleet.toml)")
    m.add_argument("--as", dest="identity", default="", metavar="ID", help="whose CURVE key to send with")
    m.add_argument("--timeout", type=positive_float, default=2.0, metavar="S")
    m.add_argument("--json", action="store_true")
    m.set_defaults(handler=mode_command)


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


def _load(args: argparse.Namespace) -> tuple[FleetConfig, Path, str]:
    import sys

    from qbotd.config.fleet import default_fleet_config_path, load_fleet_config
    from qbotd.core.logsetup import configure
    from qbotd.mesh.keys import resolve_keys_dir

    configure("fleet-cli", "warning", stream=sys.stderr)  # stdout is for the answer
    path = args.fleet or default_fleet_config_path()
    fleet = load_fleet_config(path)
    if not fleet.robots:
        raise CliError(f"{path}: no [[robots]]")
    keys_dir = resolve_keys_dir(Path(path), fleet)
    return fleet, keys_dir, _identity(fleet, keys_dir, args.identity)


def _discovery_wait_s(fleet: FleetConfig) -> float:
    """How long a beacon may take to arrive (one jittered interval) plus connection set-up."""
    return 1.1 * fleet.discovery.interval_s + 1.0 if fleet.discovery.enabled else 0.0


def mode_command(args: argparse.Namespace) -> int:
    """Send ``set_mode`` (or ``stop`` for mode ``stopped``) and print the robot's answer."""
    import asyncio

    from qbotd.mesh.node import MeshNode

    fleet, keys_dir, identity = _load(args)
    if args.robot not in {m.id for m in fleet.robots} and not fleet.discovery.enabled:
        raise CliError(f"{args.robot}: not in the fleet", exit_code=2)

    async def send() -> Any:
        node = MeshNode(identity, fleet, keys_dir=keys_dir, listen_only=True)
        await node.start()
        try:
            if args.robot not in node.router_endpoints:  # learn it from the robot's beacon
                deadline = node.now() + _discovery_wait_s(fleet)
                while args.robot not in node.router_endpoints and node.now() < deadline:
                    await asyncio.sleep(0.05)
                if args.robot not in node.router_endpoints:
                    raise CliError(f"{args.robot}: no beacon heard within {_discovery_wait_s(fleet):g} s "
                                   "(not running, another fleet_name, or its key is not in keys_dir)")
            kind = "stop" if args.mode == "stopped" else "set_mode"
            return await node.send_command(args.robot, kind, args.mode, timeout_s=args.timeout)
        finally:
            await node.stop()

    ack = asyncio.run(send())
    if ack is None:
        raise CliError(f"{args.robot}: no answer within {args.timeout:g} s (not running, or our key is not trusted)")
    if args.json:
        print_json({"robot": args.robot, "ok": ack.ok, "detail": ack.detail})
    else:
        print(f"{args.robot}: {'ok' if ack.ok else 'refused'} ({ack.detail})")
    return 0 if ack.ok else 1


def status_command(args: argparse.Namespace) -> int:
    import asyncio

    from qbotd.mesh.node import MeshNode

    fleet, keys_dir, identity = _load(args)
    listen_s = max(args.listen, _discovery_wait_s(fleet))

    async def listen() -> dict[str, Any]:
        node = MeshNode(identity, fleet, keys_dir=keys_dir, listen_only=True)
        await node.start()
        task = asyncio.create_task(node.run())
        try:
            await asyncio.sleep(listen_s)
        finally:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
            now = node.now()
            rows = node.peers.snapshot(now)
            dropped = dict(node.inbox.dropped)
            beacons = node.discovery.filter if node.discovery is not None else None
            discovered = sorted(beacons.known) if beacons is not None else []
            beacons_dropped = dict(beacons.dropped) if beacons is not None else {}
            await node.stop()
        heard = {r["id"] for r in rows}
        for m in fleet.robots:
            if m.id not in heard:
                rows.append({"id": m.id, "alive": False, "mode": None, "age_s": math.inf, "pose": None, "seq": None})
        rows.sort(key=lambda r: str(r["id"]))
        return {"listened_s": listen_s, "as": identity, "security": fleet.mesh.security,
                "peers": rows, "dropped": dropped, "discovered": discovered, "beacons_dropped": beacons_dropped}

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
