"""Fitted GPR models kept per (robot, query space), kept up to date as the database changes.

The caller passes an opaque, hashable ``version`` token for the CMPs of that robot and space
(the DB layer can use e.g. ``(max(cmps.version), count)``); a model is reused while the token
is unchanged. When it changes:

* ``get`` refits from all examples (``load_examples``);
* ``get_from`` reads the examples' keys and revisions from an ``ExampleSource``, loads only
  the new and changed ones and updates the cached model (``GprModel.updated``: no refit).
  A full fit remains the fallback: no cached model yet, more changes than
  ``MAX_CHANGE_SHARE`` of its examples, or an update the frozen normalisation cannot take.

An update keeps the hyperparameters. Once the examples have grown (or shrunk) by
``REFIT_GROWTH`` since they were chosen, a background thread refits them from the model's
own examples and swaps the result in, replaying what changed meanwhile; requests keep the
current model until then and never wait for it.

Fitting holds a lock per (robot, space) only, so a slow fit for one robot never blocks queries
for another, and concurrent requests for the same stale key fit once and share the result.
"""

from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from types import TracebackType

from server.learning.cmp import Cmp
from server.learning.errors import InvalidInputError
from server.learning.gpr.model import GprModel
from server.learning.gpr.source import Changes, ExampleSource, Snapshot
from server.learning.gpr.space import QuerySpace

log = logging.getLogger(__name__)

FitFunction = Callable[[Sequence[Cmp], QuerySpace], GprModel]
RefitFunction = Callable[[GprModel], GprModel]
Key = tuple[str, QuerySpace]

#: Hyperparameters are chosen anew once the example count is this factor above (or below)
#: the count they were chosen at.
REFIT_GROWTH = 2.0
#: A miss with more changed examples than this share of the model's (and than
#: ``MIN_CHANGES``) is a full fit: one factorisation beats that many updates.
MAX_CHANGE_SHARE = 0.25
MIN_CHANGES = 64


@dataclass(frozen=True)
class _Entry:
    version: Hashable
    model: GprModel
    snapshot: Snapshot | None = None  # None for ``get``'s entries: they always refit


class GprCache:
    """A bounded LRU of fitted models; thread-safe; owns its background refit threads.

    ``fit_count`` counts the models built on a miss, ``full_fit_count`` + ``update_count``;
    ``refit_count`` the background refits swapped in, ``hit_count`` the hits.
    """

    def __init__(
        self,
        *,
        max_entries: int = 32,
        fit: FitFunction = GprModel.fit,
        refit: RefitFunction = GprModel.refitted,
    ) -> None:
        if int(max_entries) != max_entries or max_entries < 1:
            raise InvalidInputError("max_entries", f"must be an integer >= 1, got {max_entries!r}")
        self._max_entries = int(max_entries)
        self._fit, self._refit = fit, refit
        self._entries: OrderedDict[Key, _Entry] = OrderedDict()
        self._lock = threading.Lock()
        self._key_locks: dict[Key, threading.Lock] = {}
        self._refits: dict[Key, threading.Thread] = {}
        self._closed = False
        self.full_fit_count = self.update_count = self.refit_count = self.hit_count = 0
        self.refit_error: BaseException | None = None

    @property
    def fit_count(self) -> int:
        return self.full_fit_count + self.update_count

    def __len__(self) -> int:
        with self._lock:
            return len(self._entries)

    def __enter__(self) -> GprCache:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Start no more refits and wait for the running ones."""
        with self._lock:
            self._closed = True
        self.wait_for_refits()

    def wait_for_refits(self, timeout_s: float | None = None) -> bool:
        """Wait for the background refits running now; False if one outlived ``timeout_s``."""
        with self._lock:
            threads = list(self._refits.values())
        for thread in threads:
            thread.join(timeout_s)
        return not any(thread.is_alive() for thread in threads)

    def cached(self, robot: str, space: QuerySpace, version: Hashable) -> GprModel | None:
        """The model already fitted for ``robot`` and ``space`` at ``version``, else None:
        never fits or updates (a caller on an event loop asks this first)."""
        return self._lookup(self._key(robot, space, version), version)

    def _lookup(self, key: Key, version: Hashable) -> GprModel | None:
        with self._lock:
            entry = self._entries.get(key)
            if entry is None or entry.version != version:
                return None
            self._entries.move_to_end(key)
            self.hit_count += 1
            return entry.model

    def _key(self, robot: str, space: QuerySpace, version: Hashable) -> Key:
        if not isinstance(robot, str) or not robot:
            raise InvalidInputError("robot", "must be a non-empty string")
        if not isinstance(space, QuerySpace):
            raise InvalidInputError("space", "must be a QuerySpace")
        try:
            hash(version)
        except TypeError:
            raise InvalidInputError("version", "must be hashable") from None
        return (robot, space)

    def _key_lock(self, key: Key) -> threading.Lock:
        with self._lock:
            return self._key_locks.setdefault(key, threading.Lock())

    def _store(self, key: Key, entry: _Entry) -> None:
        with self._lock:
            self._entries[key] = entry
            self._entries.move_to_end(key)
            while len(self._entries) > self._max_entries:
                evicted, _ = self._entries.popitem(last=False)
                self._key_locks.pop(evicted, None)

    def get(
        self,
        robot: str,
        space: QuerySpace,
        version: Hashable,
        load_examples: Callable[[], Sequence[Cmp]],
    ) -> GprModel:
        """The model for ``robot`` and ``space`` at ``version``; ``load_examples`` is called only
        when a (re)fit is needed. Errors of the fit propagate and cache nothing."""
        key = self._key(robot, space, version)
        model = self._lookup(key, version)
        if model is not None:
            return model
        with self._key_lock(key):
            model = self._lookup(key, version)  # another thread may have fitted meanwhile
            if model is not None:
                return model
            model = self._fit(load_examples(), space)
            with self._lock:
                self.full_fit_count += 1
            self._store(key, _Entry(version, model))
            return model

    def get_from(
        self, robot: str, space: QuerySpace, version: Hashable, source: ExampleSource
    ) -> GprModel:
        """As ``get``, but a changed ``version`` updates the cached model with what changed in
        ``source`` when it can, instead of refitting. Errors propagate and cache nothing."""
        key = self._key(robot, space, version)
        model = self._lookup(key, version)
        if model is not None:
            return model
        with self._key_lock(key):
            model = self._lookup(key, version)
            if model is not None:
                return model
            with self._lock:
                entry = self._entries.get(key)
            revisions = dict(source.revisions())
            built = None
            if entry is not None and entry.snapshot is not None:
                built = self._update(entry.model, entry.snapshot, revisions, source)
            if built is None:
                loaded = source.load(list(revisions))
                model = self._fit([cmp for _, cmp in loaded], space)
                snapshot = Snapshot(revisions, tuple(key for key, _ in loaded))
                with self._lock:
                    self.full_fit_count += 1
            else:
                model, snapshot = built
            self._store(key, _Entry(version, model, snapshot))
            self._maybe_refit(key, model, snapshot)
            return model

    def _update(
        self,
        model: GprModel,
        snapshot: Snapshot,
        revisions: dict[Hashable, Hashable],
        source: ExampleSource,
    ) -> tuple[GprModel, Snapshot] | None:
        changes = Changes.between(snapshot.revisions, revisions)
        if not changes:  # the token moved but no example did
            return model, Snapshot(revisions, snapshot.rows)
        if len(changes) > max(MIN_CHANGES, MAX_CHANGE_SHARE * model.n_examples):
            return None
        loaded = source.load(list(changes.added)) if changes.added else []
        updated = model.updated(
            added=[cmp for _, cmp in loaded], removed=changes.row_indices(snapshot.rows)
        )
        if updated is None:
            return None
        rows = changes.kept(snapshot.rows) + tuple(k for k, _ in loaded)
        with self._lock:
            self.update_count += 1
        return updated, Snapshot(revisions, rows)

    def _maybe_refit(self, key: Key, model: GprModel, snapshot: Snapshot) -> None:
        n, n_fitted = model.n_examples, model.state.n_fitted
        if n < REFIT_GROWTH * n_fitted and n * REFIT_GROWTH > n_fitted:
            return
        with self._lock:
            if self._closed or key in self._refits:
                return
            thread = threading.Thread(
                target=self._refit_in_background,
                args=(key, model, snapshot),
                name=f"gpr-refit-{key[0]}-{key[1].name}",
                daemon=True,
            )
            self._refits[key] = thread
        thread.start()

    def _refit_in_background(self, key: Key, model: GprModel, snapshot: Snapshot) -> None:
        try:
            fresh = self._refit(model)  # no lock held: requests go on with ``model``
            with self._lock:
                key_lock = self._key_locks.get(key)
            if key_lock is None:  # evicted meanwhile
                return
            with key_lock:
                with self._lock:
                    entry = self._entries.get(key)
                if entry is None or entry.snapshot is None:
                    return
                replayed = _replay(fresh, snapshot, entry)
                if replayed is None:
                    return
                self._store(key, _Entry(entry.version, *replayed))
                with self._lock:
                    self.refit_count += 1
        except Exception as exc:  # a failed refit leaves the current model serving
            log.warning("background GPR refit of %s failed: %r", key, exc)
            self.refit_error = exc
        finally:
            with self._lock:
                self._refits.pop(key, None)

    def invalidate(self, robot: str | None = None) -> None:
        """Drop the models of ``robot`` (all robots if None)."""
        with self._lock:
            for key in [k for k in self._entries if robot is None or k[0] == robot]:
                del self._entries[key]


def _replay(fresh: GprModel, snapshot: Snapshot, entry: _Entry) -> tuple[GprModel, Snapshot] | None:
    """``fresh`` (refitted on ``snapshot``'s rows) with the changes the cache took since."""
    current = entry.snapshot
    assert current is not None
    changes = Changes.between(snapshot.revisions, current.revisions)
    if not changes:
        return fresh, current
    kept = changes.kept(snapshot.rows)
    kept_set = set(kept)
    index = {k: i for i, k in enumerate(current.rows)}
    new_rows = [index[k] for k in current.rows if k not in kept_set]
    C_new = entry.model.queries[new_rows] if new_rows else None
    Y_new = entry.model.outputs[new_rows] if new_rows else None
    replayed = fresh.updated_rows(C_new, Y_new, changes.row_indices(snapshot.rows))
    if replayed is None:
        return None
    rows = (*kept, *(current.rows[i] for i in new_rows))
    return replayed, Snapshot(current.revisions, rows)
