"""``qbotd dock``: drive a running robot onto its docking station (the ``docking`` mode)."""

from __future__ import annotations

import argparse
from typing import Any

from qbotd.cli.client import _add_common, call, socket_path
from qbotd.cli.common import print_json


def register(sub: Any) -> None:
    p = sub.add_parser("dock", help="drive onto the docking station (dock IR beacons); ends stopped, charging")
    _add_common(p)
    p.set_defaults(handler=dock_command)


def dock_command(args: argparse.Namespace) -> int:
    result = call(socket_path(args), {"cmd": "mode", "mode": "docking"})
    if args.json:
        print_json(result)
    else:
        print(f"docking (was {result['previous']}); qbotd status shows the dock state and the charger")
    return 0
