"""One logging configuration for `cmpdb serve` and `cmpdb worker` (and their job processes).

Every record carries the request id of the HTTP request it was logged in and the id of the
job it belongs to (``-`` outside either), as text or, with ``json=True``, one JSON object per
line. Level and format come from ``CMPDB_LOG_LEVEL`` / ``CMPDB_LOG_JSON`` or ``--log-level``
/ ``--log-json``.
"""

from __future__ import annotations

import contextvars
import faulthandler
import io
import json as jsonlib
import logging
import logging.config
import sys
import time
from typing import TextIO

request_id: contextvars.ContextVar[str] = contextvars.ContextVar("request_id", default="-")
job_id: contextvars.ContextVar[str] = contextvars.ContextVar("job_id", default="-")
LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")
TEXT_FORMAT = "%(asctime)s %(levelname)s %(name)s [req=%(request_id)s job=%(job_id)s] %(message)s"


class ContextFilter(logging.Filter):
    """Adds ``request_id`` and ``job_id`` to every record from the context variables."""

    def filter(self, record: logging.LogRecord) -> bool:
        record.request_id = getattr(record, "request_id", None) or request_id.get()
        record.job_id = getattr(record, "job_id", None) or job_id.get()
        return True


class JsonFormatter(logging.Formatter):
    """One JSON object per record: time, level, logger, message, request_id, job_id."""

    def format(self, record: logging.LogRecord) -> str:
        entry = {
            "time": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created))
            + f".{int(record.msecs):03d}Z",
            "level": record.levelname,
            "logger": record.name,
            "message": record.getMessage(),
            "request_id": getattr(record, "request_id", "-"),
            "job_id": getattr(record, "job_id", "-"),
        }
        if record.exc_info:
            entry["exception"] = self.formatException(record.exc_info)
        return jsonlib.dumps(entry)


class StderrHandler(logging.StreamHandler):
    """A StreamHandler on whatever ``sys.stderr`` is when a record is written, not when it
    was made: a replaced and closed stream (a test runner's capture) never breaks logging."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property
    def stream(self) -> TextIO:
        return sys.stderr

    @stream.setter
    def stream(self, _value: TextIO) -> None:
        pass


def route_mujoco_warnings() -> None:
    """MuJoCo's warnings (an unstable simulation, a full contact buffer...) as WARNING records
    of the ``mujoco`` logger, instead of its default: a line on stdout and one appended to
    ``MUJOCO_LOG.TXT`` in the working directory, which a service must not write into.

    MuJoCo's errors need nothing: the Python bindings raise them as exceptions. The callback
    is global to the process (C threads of mujoco.batch included) and set once per process.
    """
    import mujoco  # here: `cmpdb --help` and the client never load MuJoCo

    mujoco.set_mju_user_warning(_mujoco_warning)


def _mujoco_warning(message: str) -> None:
    logging.getLogger("mujoco").warning("%s", message)


def configure_logging(level: str = "INFO", *, json: bool = False) -> None:
    """Route every logger (ours, uvicorn's, procrastinate's) to stderr at ``level``, and
    MuJoCo's warnings to the ``mujoco`` logger (``route_mujoco_warnings``)."""
    name = level.upper()
    if name not in LEVELS:
        raise ValueError(f"log level must be one of {', '.join(LEVELS)}, got {level!r}")
    formatter = {"()": JsonFormatter} if json else {"format": TEXT_FORMAT}
    logging.config.dictConfig(
        {
            "version": 1,
            "disable_existing_loggers": False,
            "filters": {"context": {"()": ContextFilter}},
            "formatters": {"main": formatter},
            "handlers": {
                "stderr": {
                    "()": StderrHandler,
                    "formatter": "main",
                    "filters": ["context"],
                }
            },
            "root": {"handlers": ["stderr"], "level": name},
            # uvicorn's own handlers would print each line twice: its loggers propagate here.
            "loggers": {
                "uvicorn": {"handlers": [], "propagate": True},
                "uvicorn.error": {"handlers": [], "propagate": True},
                "uvicorn.access": {"handlers": [], "propagate": False},
            },
        }
    )
    route_mujoco_warnings()


def log_fatal_signals() -> None:
    """On a fatal signal (SIGSEGV, SIGBUS, SIGFPE, SIGABRT, SIGILL), print every thread's
    Python stack to stderr before the process dies: the one death a process cannot log
    itself. SQLite writes its -shm file through a memory map, and a write to a page of a
    file made immutable meanwhile is a SIGBUS (issue 28): db/engine.py refuses transactions
    on such files first, and this names the rare one that got past that check."""
    if faulthandler.is_enabled():
        return
    try:
        faulthandler.enable(all_threads=True)
    except (AttributeError, ValueError, io.UnsupportedOperation):  # stderr without a file
        logging.getLogger(__name__).warning("no stack dump on fatal signals: stderr has no fd")
