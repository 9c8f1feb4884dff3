"""Serialized public CMPs keyed by (id, version): GET /cmps/{id} reads one integer from the
database and answers from memory when nothing changed.

Coherent across processes: every write through the ORM increments ``cmps.version``
(optimistic concurrency), so another process's change is seen as a new key. Ids are never
reused (AUTOINCREMENT on SQLite, a sequence on PostgreSQL), so a deleted CMP's entry can
never answer for a new one.
"""

from __future__ import annotations

import threading
from collections import OrderedDict


class PublicJsonCache:
    def __init__(self, max_entries: int = 4096) -> None:
        self.max_entries = max_entries
        self._entries: OrderedDict[tuple[int, int], bytes] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, cmp_id: int, version: int) -> bytes | None:
        with self._lock:
            body = self._entries.get((cmp_id, version))
            if body is not None:
                self._entries.move_to_end((cmp_id, version))
            return body

    def put(self, cmp_id: int, version: int, body: bytes) -> None:
        with self._lock:
            self._entries[(cmp_id, version)] = body
            self._entries.move_to_end((cmp_id, version))
            while len(self._entries) > self.max_entries:
                self._entries.popitem(last=False)
