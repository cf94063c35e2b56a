"""``qbotd config check|show|init``: validate a robot or fleet config, print the effective values, or
write editable copies of the packaged defaults."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import msgspec

from qbotd.cli.common import CliError, add_config_options, print_json
from qbotd.config import load_fleet_config, load_robot_config
from qbotd.core import defaults
from qbotd.core.toml import parse_override


def register(sub: Any) -> None:
    parser: argparse.ArgumentParser = sub.add_parser("config", help="validate and show configuration")
    config_sub = parser.add_subparsers(dest="config_command", metavar="ACTION", parser_class=type(parser))
    config_sub.required = True
    for name, help_text in (("check", "validate; exit 0 when valid"), ("show", "print the effective values as JSON")):
        p = config_sub.add_parser(name, help=help_text)
        add_config_options(p)
        p.add_argument("--fleet", type=Path, default=None, help="also validate this fleet.toml (--set fleet.KEY=VALUE overrides it)")
        p.set_defaults(handler=_show if name == "show" else _check)
    p = config_sub.add_parser("init", help="write editable copies of the default robot.toml, fleet.toml and scenarios")
    p.add_argument("dir", type=Path, metavar="DIR", help="destination directory (created), e.g. /etc/qbotd")
    p.add_argument("--force", action="store_true", help="overwrite files that exist")
    p.add_argument("--json", action="store_true", help="print the files written as JSON")
    p.set_defaults(handler=_init)


def _load(args: argparse.Namespace) -> dict[str, Any]:
    # ``--set fleet.mesh.rate_hz=5`` is a fleet.toml key (``mesh.rate_hz``); every other --set is robot.toml's.
    fleet_sets = [t.removeprefix("fleet.") for t in args.overrides if t.startswith("fleet.")]
    if fleet_sets and args.fleet is None:
        raise CliError(f"--set fleet.{fleet_sets[0]}: a fleet key needs --fleet FILE", exit_code=2)
    robot = load_robot_config(args.config, [parse_override(t) for t in args.overrides if not t.startswith("fleet.")])
    out: dict[str, Any] = {}
    if args.fleet is not None:
        fleet = load_fleet_config(args.fleet, [parse_override(t) for t in fleet_sets])
        robot = fleet.with_start_pose(robot, str(args.fleet))  # as `qbotd run --fleet` would start it
        out["fleet"] = msgspec.to_builtins(fleet)
    from qbotd.drivers.registry import driver_settings

    settings = driver_settings(robot)  # the selected driver validates its own table
    shown = msgspec.to_builtins(robot)
    shown.pop("source", None)
    tables = shown.pop("drivers", {})
    if settings is not None:
        tables[robot.robot.driver] = msgspec.to_builtins(settings)
    return {"robot": {**shown, **tables}, **out}


def _check(args: argparse.Namespace) -> int:
    data = _load(args)
    vision = data["robot"]["vision"]
    if vision["method"] == "learned":
        # The daemon's startup check loads the same file: a bad one is reported here first.
        from qbotd.perception.modelfile import load_model
        from qbotd.perception.verifier import Verifier

        Verifier(load_model(Path(vision["model_file"]) if vision["model_file"] else None))
    used = [str(args.config or defaults.robot_config_path())]
    if args.fleet is not None:
        used.append(str(args.fleet))
    print(f"config OK: {', '.join(used)}")
    return 0


def _init(args: argparse.Namespace) -> int:
    try:
        written = defaults.write_defaults(args.dir, force=args.force)
    except FileExistsError as exc:
        raise CliError(f"{exc}; nothing written (--force overwrites)", exit_code=2) from None
    except OSError as exc:
        raise CliError(f"{args.dir}: cannot write the defaults ({exc.strerror or exc})") from None
    if args.json:
        print_json({"dir": str(args.dir), "files": [str(p) for p in written]})
    else:
        for path in written:
            print(path)
    return 0


def _show(args: argparse.Namespace) -> int:
    print_json(_load(args))
    return 0
