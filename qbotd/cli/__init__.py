"""The ``qbotd`` command line.

Every module in this package that defines ``register(subparsers)`` adds its sub-commands, so a
feature brings its own commands without editing a central list.  Handlers take the parsed
``argparse.Namespace`` and return an exit code.  Expected failures (bad config, bad arguments,
unreadable input, a daemon that is not running, …) are ``QbotdError``s (``CliError``, ``ConfigError``,
…), caught here once: one line on stderr and the error's ``exit_code``, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Callable, Sequence

from qbotd import __version__
from qbotd.core.errors import QbotdError

Handler = Callable[[argparse.Namespace], int]


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as one line plus a hint, exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="qbotd", description="Find, follow and encircle a ball with QBot2 robots.")
    parser.add_argument("--version", action="version", version=f"qbotd {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    import qbotd.cli as package

    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda m: m.name):
        if info.name == "common":
            continue
        module = importlib.import_module(f"qbotd.cli.{info.name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``qbotd`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    handler: Handler = args.handler
    try:
        return handler(args)
    except QbotdError as exc:
        print(f"qbotd: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0
