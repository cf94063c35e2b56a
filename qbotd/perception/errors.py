"""Errors perception raises for input it cannot use."""

from __future__ import annotations

from qbotd.core.errors import QbotdError


class FrameError(QbotdError, ValueError):
    """A frame (or image file) that cannot be processed: wrong shape, dtype, size, or unreadable.

    The daemon's vision task logs it, counts it and goes on with the next frame; the CLI prints the
    message on one line and exits non-zero.
    """
