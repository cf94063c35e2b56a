"""structlog configured as its production docs advise, stdlib loggers routed through it.

JSON lines on stdout when stdout is not a TTY (journald stores them), a readable console renderer on
a TTY.  Every line carries ``robot_id`` (bound once with :func:`configure`) and ``component`` (bound
per logger with :func:`get_logger`).  Loggers of transitions, zmq and asyncio go through the same
processors; transitions is raised to WARNING because it logs every enter/exit at INFO.
"""

from __future__ import annotations

import logging
import sys
from typing import Any, Literal, TextIO

import structlog

Level = Literal["debug", "info", "warning", "error"]

_LEVELS = {"debug": logging.DEBUG, "info": logging.INFO, "warning": logging.WARNING, "error": logging.ERROR}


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
    root.handlers[:] = [handler]
    root.setLevel(numeric)
    logging.getLogger("transitions").setLevel(max(numeric, logging.WARNING))
    structlog.contextvars.clear_contextvars()
    if robot_id:
        structlog.contextvars.bind_contextvars(robot_id=robot_id)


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
