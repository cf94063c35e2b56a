"""structlog configured as its production docs advise, stdlib loggers routed through it.

JSON lines on stdout when stdout is not a TTY (journald stores them), a readable console renderer on
a TTY.  Every line carries ``robot_id`` (bound once with :func:`configure`) and ``component`` (bound
per logger with :func:`get_logger`).  Loggers of transitions, zmq and asyncio go through the same
processors; transitions is raised to WARNING because it logs every enter/exit at INFO.

Logging never blocks the caller (the control loop): records go into a bounded queue and one writer
thread renders and writes them.  A stdout that does not drain — a pipe nobody reads (``qbotd run |
less`` paused), Ctrl-S in a terminal, a stuck collector — stalls only that thread; once the queue
holds :data:`QUEUE_CAPACITY` records, new ones are dropped and counted (:func:`log_stats`, in the
daemon's status as ``log``), and the writer reports the count in a ``log lines dropped`` warning
when it can write again.  At exit the queue is drained for at most :data:`EXIT_FLUSH_S`.
"""

from __future__ import annotations

import contextvars
import logging
import queue
import sys
import threading
import time
from typing import Any, Literal, TextIO

import structlog

Level = Literal["debug", "info", "warning", "error"]

_LEVELS = {"debug": logging.DEBUG, "info": logging.INFO, "warning": logging.WARNING, "error": logging.ERROR}
QUEUE_CAPACITY = 1000
"""Records waiting for the writer thread; past this, new records are dropped and counted."""
EXIT_FLUSH_S = 1.0


class QueuedHandler(logging.Handler):
    """Hands records to a writer thread through a bounded queue: ``emit`` never blocks.

    The writer thread runs ``target`` (the real stream handler, with the structlog formatter) in
    the context :func:`configure` bound (so stdlib loggers' lines still carry ``robot_id``).
    """

    def __init__(self, target: logging.Handler, capacity: int = QUEUE_CAPACITY) -> None:
        super().__init__()
        self.target = target
        self._queue: queue.Queue[logging.LogRecord | None] = queue.Queue(capacity)
        self.dropped = 0
        self._reported = 0
        context = contextvars.copy_context()
        self._thread = threading.Thread(target=context.run, args=(self._run,), name="log-writer", daemon=True)
        self._thread.start()

    @property
    def queued(self) -> int:
        return self._queue.qsize()

    def emit(self, record: logging.LogRecord) -> None:
        if isinstance(record.msg, str) and record.args:
            # Freeze %-style arguments now: they may change before the writer renders them.
            record.msg, record.args = record.getMessage(), None
        elif isinstance(record.msg, dict) and record.msg.get("exc_info") is True:
            # structlog's .exception(): the writer thread has no current exception; take it here.
            record.msg["exc_info"] = sys.exc_info()
        try:
            self._queue.put_nowait(record)
        except queue.Full:
            self.dropped += 1

    def _run(self) -> None:
        while True:
            record = self._queue.get()
            if record is None:
                return
            lost = self.dropped - self._reported
            if lost:
                self._reported += lost
                self.target.handle(_dropped_record(lost))
            self.target.handle(record)

    def flush(self, timeout_s: float = EXIT_FLUSH_S) -> None:
        """Wait (bounded) until the writer has taken every queued record."""
        deadline = time.monotonic() + timeout_s
        while self._queue.qsize() and time.monotonic() < deadline and self._thread.is_alive():
            time.sleep(0.005)
        self.target.flush()

    def close(self) -> None:
        self.flush()
        try:
            self._queue.put_nowait(None)
        except queue.Full:
            pass
        self._thread.join(EXIT_FLUSH_S)
        super().close()


def _dropped_record(count: int) -> logging.LogRecord:
    record = logging.LogRecord("logsetup", logging.WARNING, __file__, 0, "log lines dropped", None, None)
    record.__dict__["dropped"] = count
    record.__dict__["reason"] = "the log stream did not drain (a pipe nobody reads, a paused terminal)"
    return record


_active: QueuedHandler | None = None


def log_stats() -> dict[str, int]:
    """Records dropped because the log stream did not drain, and records waiting to be written."""
    if _active is None:
        return {"dropped": 0, "queued": 0}
    return {"dropped": _active.dropped, "queued": _active.queued}


def _shared_processors() -> list[Any]:
    return [
        structlog.contextvars.merge_contextvars,
        structlog.stdlib.add_log_level,
        structlog.processors.TimeStamper(fmt="iso", utc=True),
    ]


def configure(
    robot_id: str = "",
    level: Level = "info",
    *,
    json: bool | None = None,
    stream: TextIO | None = None,
) -> None:
    """Configure structlog and the stdlib root logger once per process.

    ``json=None`` picks JSON when ``stream`` is not a TTY.  Logs go to ``stream`` (stdout by
    default) unbuffered line by line, so journald sees them as they happen.
    """
    stream = stream or sys.stdout
    use_json = not stream.isatty() if json is None else json
    renderer: Any = (
        structlog.processors.JSONRenderer()
        if use_json
        else structlog.dev.ConsoleRenderer(colors=stream.isatty())
    )
    numeric = _LEVELS[level]
    structlog.configure(
        processors=[
            *_shared_processors(),
            structlog.processors.StackInfoRenderer(),
            structlog.stdlib.ProcessorFormatter.wrap_for_formatter,
        ],
        wrapper_class=structlog.make_filtering_bound_logger(numeric),
        logger_factory=structlog.stdlib.LoggerFactory(),
        cache_logger_on_first_use=True,
    )
    formatter = structlog.stdlib.ProcessorFormatter(
        foreign_pre_chain=[*_shared_processors(), structlog.stdlib.ExtraAdder(), _component_from_logger],
        processors=[
            structlog.stdlib.ProcessorFormatter.remove_processors_meta,
            structlog.processors.format_exc_info if use_json else _identity,
            renderer,
        ],
    )
    handler = logging.StreamHandler(stream)
    handler.setFormatter(formatter)
    root = logging.getLogger()
    global _active
    if _active is not None:
        root.removeHandler(_active)
        _active.close()
    structlog.contextvars.clear_contextvars()
    if robot_id:
        structlog.contextvars.bind_contextvars(robot_id=robot_id)
    _active = QueuedHandler(handler)  # its writer thread starts in this context (robot_id bound)
    root.handlers[:] = [_active]
    root.setLevel(numeric)
    logging.getLogger("transitions").setLevel(max(numeric, logging.WARNING))


def _identity(_: Any, __: str, event_dict: Any) -> Any:
    return event_dict


def _component_from_logger(_: Any, __: str, event_dict: Any) -> Any:
    """Lines from stdlib loggers (transitions, zmq, asyncio) name their logger as the component."""
    record = event_dict.get("_record")
    if record is not None:
        event_dict.setdefault("component", record.name)
    return event_dict


def get_logger(component: str, **bound: Any) -> Any:
    """A structlog logger whose lines carry ``component`` (and anything in ``bound``)."""
    return structlog.get_logger(component).bind(component=component, **bound)
