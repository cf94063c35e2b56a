"""``qbotd bench …``: performance targets are measured here, not asserted in tests.

Each module in ``qbotd.bench`` that defines ``register(subparsers)`` adds one benchmark.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
from typing import Any


def register(sub: Any) -> None:
    parser: argparse.ArgumentParser = sub.add_parser("bench", help="run a benchmark and report numbers")
    bench_sub = parser.add_subparsers(dest="bench", metavar="BENCHMARK", parser_class=type(parser))
    bench_sub.required = True
    import qbotd.bench as package

    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"qbotd.bench.{info.name}")
        if hasattr(module, "register"):
            module.register(bench_sub)
