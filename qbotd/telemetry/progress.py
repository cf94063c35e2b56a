"""A progress bar for long simulations: tqdm on a terminal, silent otherwise.

``with progress(total=steps, desc="sim", json_mode=args.json) as bar: … bar.update(1)``.
Silent when ``json_mode`` is set (stdout carries one JSON object and nothing else) or when stderr
is not a TTY (CI logs, pipes); the bar goes to stderr so stdout stays clean.
"""

from __future__ import annotations

import sys
from types import TracebackType
from typing import Any, TextIO


class Progress:
    """Counts steps; draws them with tqdm when enabled."""

    def __init__(self, total: float | None, desc: str, *, enabled: bool, stream: TextIO, unit: str) -> None:
        self.total = total
        self.count = 0.0
        self.enabled = enabled
        self._bar: Any = None
        if enabled:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=desc, file=stream, unit=unit, dynamic_ncols=True, leave=False)

    def update(self, n: float = 1) -> None:
        self.count += n
        if self._bar is not None:
            self._bar.update(n)

    def set_postfix(self, **values: Any) -> None:
        """Short live figures next to the bar, e.g. ``sim_s=12.5``."""
        if self._bar is not None:
            self._bar.set_postfix(values, refresh=False)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


def progress(
    total: float | None,
    desc: str = "",
    *,
    json_mode: bool = False,
    stream: TextIO | None = None,
    unit: str = "step",
) -> Progress:
    """A :class:`Progress`, drawing only when ``stream`` (stderr) is a TTY and not ``json_mode``."""
    stream = stream or sys.stderr
    enabled = not json_mode and bool(getattr(stream, "isatty", lambda: False)())
    return Progress(total, desc, enabled=enabled, stream=stream, unit=unit)
