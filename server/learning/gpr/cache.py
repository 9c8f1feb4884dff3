"""Fitted GPR models kept per (robot, query space), refitted only when the database changes.

The caller passes an opaque, hashable ``version`` token for the CMPs of that robot and space
(the DB layer can use e.g. ``(max(cmps.version), count)``); a model is reused while the token
is unchanged and refitted once when it changes. Fitting holds a lock per (robot, space) only,
so a slow fit for one robot never blocks queries for another, and concurrent requests for
the same stale key fit once and share the result.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass

from server.learning.cmp import Cmp
from server.learning.errors import InvalidInputError
from server.learning.gpr.model import GprModel
from server.learning.gpr.space import QuerySpace

FitFunction = Callable[[Sequence[Cmp], QuerySpace], GprModel]


@dataclass(frozen=True)
class _Entry:
    version: Hashable
    model: GprModel


class GprCache:
    """A bounded LRU of fitted models; thread-safe. ``fit_count`` counts refits."""

    def __init__(self, *, max_entries: int = 32, fit: FitFunction = GprModel.fit) -> None:
        if int(max_entries) != max_entries or max_entries < 1:
            raise InvalidInputError("max_entries", f"must be an integer >= 1, got {max_entries!r}")
        self._max_entries = int(max_entries)
        self._fit = fit
        self._entries: OrderedDict[tuple[str, QuerySpace], _Entry] = OrderedDict()
        self._lock = threading.Lock()
        self._key_locks: dict[tuple[str, QuerySpace], threading.Lock] = {}
        self.fit_count = 0
        self.hit_count = 0

    def __len__(self) -> int:
        with self._lock:
            return len(self._entries)

    def _lookup(self, key: tuple[str, QuerySpace], version: Hashable) -> GprModel | None:
        with self._lock:
            entry = self._entries.get(key)
            if entry is None or entry.version != version:
                return None
            self._entries.move_to_end(key)
            self.hit_count += 1
            return entry.model

    def get(
        self,
        robot: str,
        space: QuerySpace,
        version: Hashable,
        load_examples: Callable[[], Sequence[Cmp]],
    ) -> GprModel:
        """The model for ``robot`` and ``space`` at ``version``; ``load_examples`` is called only
        when a (re)fit is needed. Errors of the fit propagate and cache nothing."""
        if not isinstance(robot, str) or not robot:
            raise InvalidInputError("robot", "must be a non-empty string")
        if not isinstance(space, QuerySpace):
            raise InvalidInputError("space", "must be a QuerySpace")
        try:
            hash(version)
        except TypeError:
            raise InvalidInputError("version", "must be hashable") from None
        key = (robot, space)
        model = self._lookup(key, version)
        if model is not None:
            return model
        with self._lock:
            key_lock = self._key_locks.setdefault(key, threading.Lock())
        with key_lock:
            model = self._lookup(key, version)  # another thread may have fitted meanwhile
            if model is not None:
                return model
            model = self._fit(load_examples(), space)
            with self._lock:
                self.fit_count += 1
                self._entries[key] = _Entry(version, model)
                self._entries.move_to_end(key)
                while len(self._entries) > self._max_entries:
                    evicted, _ = self._entries.popitem(last=False)
                    self._key_locks.pop(evicted, None)
            return model

    def invalidate(self, robot: str | None = None) -> None:
        """Drop the models of ``robot`` (all robots if None)."""
        with self._lock:
            for key in [k for k in self._entries if robot is None or k[0] == robot]:
                del self._entries[key]
