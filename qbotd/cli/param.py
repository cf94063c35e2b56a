"""``qbotd param list|get|set``: a running daemon's parameters, changed without a restart.

``qbotd param list`` shows every key with its value and whether it is live; ``get KEY…`` some of
them; ``set KEY=VALUE… [--persist]`` changes live keys (validated as robot.toml is; applied at the
daemon's next control tick; ``--persist`` also writes them to the override file beside the
daemon's config).  ``--robot ID`` picks a robot's default socket.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from qbotd.cli.client import _add_common, call, socket_path
from qbotd.cli.common import CliError, print_json


def register(sub: Any) -> None:
    p = sub.add_parser("param", help="list, get or set a running daemon's live parameters")
    p.add_argument("op", choices=["list", "get", "set"])
    p.add_argument("items", nargs="*", metavar="KEY[=VALUE]", help="get: key paths; set: KEY=VALUE pairs")
    p.add_argument("--persist", action="store_true", help="set: also write the values to the override file beside the config")
    p.add_argument("--robot", dest="robot_id_flag", metavar="ID", help="the robot whose default socket to use")
    _add_common(p)
    p.set_defaults(handler=param_command)


def request_for(args: argparse.Namespace) -> dict[str, Any]:
    if args.op == "set":
        if not args.items:
            raise CliError("param set: expected KEY=VALUE …", exit_code=2)
        return {"cmd": "param", "op": "set", "set": list(args.items), "persist": args.persist}
    if args.persist:
        raise CliError("--persist only goes with param set", exit_code=2)
    return {"cmd": "param", "op": args.op, "keys": list(args.items)}


def format_result(op: str, result: dict[str, Any]) -> str:
    if op == "set":
        lines = [f"{c['key']}: {json.dumps(c['old'])} -> {json.dumps(c['new'])}" for c in result["changed"]]
        lines = lines or ["no value changed"]
        lines.append(f"applies at the {result['applies']}")
        if result.get("persisted"):
            lines.append(f"saved to {result['persisted']}")
        return "\n".join(lines)
    rows = result["params"]
    width = max((len(r["key"]) for r in rows), default=0)
    return "\n".join(
        f"{r['key']:<{width}}  {json.dumps(r['value'])}{'' if r['live'] else '  (fixed: ' + r['reason'] + ')'}" for r in rows
    )


def param_command(args: argparse.Namespace) -> int:
    payload = request_for(args)
    if args.robot_id_flag:
        args.robot_id = args.robot_id_flag
    result = call(socket_path(args), payload)
    if args.json:
        print_json(result)
    else:
        print(format_result(args.op, result))
    return 0
