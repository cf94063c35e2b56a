"""``qbotd plot FILE.mcap -o DIR``: PNG figures of a recorded run (see ``qbotd.telemetry.plots``)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from qbotd.cli.common import CliError, positive_float, print_json


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser("plot", help="write PNG figures of a recorded run (.mcap)")
    p.add_argument("file", type=Path, metavar="FILE.mcap", help="a recording made with --record")
    p.add_argument("-o", "--out", type=Path, default=Path("plots"), metavar="DIR", help="output directory (default: plots)")
    p.add_argument("--radius", type=positive_float, default=None, metavar="M", help="encirclement radius for the error plot (default: from the recording)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from qbotd.telemetry.plots import plot_all
    from qbotd.telemetry.reading import open_recording

    recording = open_recording(args.file)
    if not recording.messages:
        raise CliError(f"{args.file}: recording has no messages")
    try:
        infos = plot_all(recording, args.out, args.radius)
    except OSError as exc:
        raise CliError(f"{args.out}: cannot write figures: {exc.strerror or exc}") from None
    if args.json:
        print_json({
            "file": str(args.file), "truncated": recording.truncated, "robots": recording.robots(),
            "figures": {i.name: str(i.path) for i in infos},
        })
        return 0
    note = " (file was not closed cleanly: read up to its last complete chunk)" if recording.truncated else ""
    print(f"{args.file}: {len(recording.messages)} messages, robots {', '.join(recording.robots()) or 'none'}{note}")
    for info in infos:
        print(f"  {info.path}")
    return 0
