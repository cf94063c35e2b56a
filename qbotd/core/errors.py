"""The one root of every qbotd exception, and the exit code it maps to.

Every error qbotd raises on purpose derives from :class:`QbotdError` (a class keeps a stdlib base
too where callers catch that, e.g. ``WorldLinkError(QbotdError, ConnectionError)``), so the CLI
catches one class once and prints one line with ``exit_code``; anything else is a bug and keeps
its traceback.
"""

from __future__ import annotations


class QbotdError(Exception):
    """A failure already phrased for the operator; the CLI exits with :attr:`exit_code`."""

    exit_code: int = 1
    """The process exit code when this error ends a command (2 = bad input, as argparse uses)."""

    def __init__(self, message: str = "", exit_code: int | None = None) -> None:
        super().__init__(message)
        if exit_code is not None:
            self.exit_code = exit_code


class ConfigError(QbotdError):
    """A configuration problem, already phrased for the operator (file: key.path: what)."""

    exit_code = 2
