"""Refuse a SQLite transaction whose files can no longer be written, before SQLite writes.

SQLite writes its WAL index (the ``-shm`` file) through a shared memory map. When that file
is made immutable (``chattr +i``) or its file system read-only while the service runs, the
next write to a page of the map is a SIGBUS from the kernel, which no error code can carry:
the process died at once with no log line (issue 28). A write (``BEGIN IMMEDIATE``) needs
the database, its WAL and its WAL index writable; a read needs the WAL index (a reader
writes its read mark there). ``access(2)`` says whether they are, for root too, and costs
one system call per file (~7 us on the 2-core host, against a cached read of tens of us).

A file made immutable between this check and SQLite's write still kills the process: the
service logs a stack dump on that signal (``server.logs.log_fatal_signals``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from db.errors import DatabaseNotWritableError


@dataclass(frozen=True)
class SqliteFiles:
    """The files of the SQLite database at ``path``."""

    path: str

    def check(self, *, write: bool) -> None:
        """Raise DatabaseNotWritableError naming the first file a transaction would write
        but cannot (files not there yet are SQLite's to create, and to fail on)."""
        index = self.path + "-shm"
        for path in (self.path, self.path + "-wal", index) if write else (index,):
            if not os.access(path, os.W_OK) and os.path.exists(path):
                raise DatabaseNotWritableError(path)
