"""``qbotd keys generate``: one CURVE key pair per robot of the fleet, for the mesh's security.

Writes ``<keys_dir>/<id>.key`` (public) and ``<id>.key_secret`` (mode 0600) with
``zmq.auth.create_certificates``.  Copy every robot's ``.key`` to every robot, and each robot's
own ``.key_secret`` only to that robot (or paste the public keys into ``fleet.toml``).  With
``[discovery] enabled`` ``--robot`` may name robots the fleet file does not list (discovery trusts
every ``<id>.key`` in ``keys_dir``).
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

from qbotd.cli.common import CliError, print_json


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser("keys", help="manage the fleet's CURVE keys")
    keys_sub = p.add_subparsers(dest="keys_command", metavar="ACTION", parser_class=type(p))
    keys_sub.required = True
    g = keys_sub.add_parser("generate", help="write one CURVE key pair per robot")
    g.add_argument("--fleet", type=Path, default=None, help="fleet.toml (default: $QBOTD_FLEET, /etc/qbotd/fleet.toml, the packaged fleet.toml)")
    g.add_argument("--out", type=Path, default=None, help="key directory (default: mesh.keys_dir next to fleet.toml)")
    g.add_argument("--robot", action="append", default=[], metavar="ID", help="only these robots (repeatable)")
    g.add_argument("--force", action="store_true", help="replace existing keys")
    g.add_argument("--json", action="store_true", help="print what was written as JSON")
    g.set_defaults(handler=generate_command)


def generate_command(args: argparse.Namespace) -> int:
    from qbotd.config.fleet import default_fleet_config_path, load_fleet_config
    from qbotd.core import defaults
    from qbotd.core.robot import ROBOT_ID_PATTERN
    from qbotd.mesh import keys

    fleet_path = args.fleet or default_fleet_config_path()
    fleet = load_fleet_config(fleet_path)
    ids = [m.id for m in fleet.robots]
    # With discovery, a robot need not be listed: its key in keys_dir is what makes it trusted.
    unknown = [r for r in args.robot if r not in ids and not fleet.discovery.enabled]
    if unknown:
        raise CliError(f"--robot {unknown[0]}: not in {fleet_path} (robots: {', '.join(ids) or 'none'})")
    # Listed ids were checked by the fleet schema; an unlisted one names a file and must be a
    # robot id too (discovery ignores any other key file, and "../x" would write outside --out).
    bad = [r for r in args.robot if not re.fullmatch(ROBOT_ID_PATTERN, r)]
    if bad:
        raise CliError(f"--robot {bad[0]!r}: not a robot id (a lower-case letter, then up to 31 of a-z0-9_-)", exit_code=2)
    chosen = args.robot or ids
    if not chosen:
        raise CliError(f"{fleet_path}: no [[robots]] to make keys for")
    out = args.out or keys.resolve_keys_dir(Path(fleet_path), fleet)
    if defaults.is_packaged(out) and not defaults.is_checkout():
        raise CliError(
            f"{out}: inside the installed package (the packaged fleet.toml); write an editable copy "
            "with `qbotd config init DIR` and pass --fleet DIR/fleet.toml, or give --out", exit_code=2
        )
    try:
        written = keys.generate(out, chosen, force=args.force)
    except OSError as exc:
        raise CliError(f"{out}: cannot write keys ({exc.strerror or exc})") from None
    publics = {rid: keys.load_pair(out, rid).public.decode() for rid in chosen}
    if args.json:
        print_json({"dir": str(out), "files": [str(p) for p in written], "public_keys": publics})
    else:
        for rid, key in publics.items():
            print(f"{rid}: {out / (rid + '.key_secret')} (public {key})")
    return 0
