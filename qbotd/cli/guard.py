"""``qbotd guard stop``: write a zero Base Control to the Kobuki, whatever the daemon did.

systemd runs it as ``ExecStopPost=`` after the service ended — however it ended (a crash, the
watchdog's SIGABRT, SIGKILL of the whole unit): the Kobuki firmware has no command timeout, so the
base is stopped here rather than trusted to be.  The running daemon's own guard process
(:mod:`qbotd.drivers.qbot2.guard`) covers the time while the service is up.
"""

from __future__ import annotations

import argparse
from typing import Any

from qbotd.cli.common import CliError, add_config_options, robot_config_from_args


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser("guard", help="the Kobuki base guard (systemd ExecStopPost)")
    guard_sub = p.add_subparsers(dest="guard_command", metavar="ACTION", parser_class=type(p))
    guard_sub.required = True
    s = guard_sub.add_parser("stop", help="write a zero wheel command to the Kobuki now")
    add_config_options(s)
    s.add_argument("--robot-id", help="override robot.id")
    s.add_argument("--serial", metavar="PATH", help="override qbot2.device (default: the config's, else /dev/kobuki)")
    s.add_argument("--count", type=int, default=3, help="stops to write, 20 ms apart (default 3)")
    s.set_defaults(handler=stop_command)


def stop_command(args: argparse.Namespace) -> int:
    from qbotd.drivers.qbot2.driver import QBot2Settings
    from qbotd.drivers.qbot2.guard import stop_device
    from qbotd.drivers.qbot2.transport import DEFAULT_DEVICE, resolve_device

    overrides = [(k, v) for k, v in (("robot.id", args.robot_id), ("qbot2.device", args.serial)) if v is not None]
    config = robot_config_from_args(args, overrides)
    try:
        device = resolve_device(config.driver_settings("qbot2", QBot2Settings).device)
    except FileNotFoundError:
        device = DEFAULT_DEVICE
    written = stop_device(device, count=max(1, args.count))
    if written == 0:
        raise CliError(f"no stop written to {device} (no device, or it does not accept writes)")
    print(f"qbotd guard: {written} stop command(s) written to {device}")
    return 0
