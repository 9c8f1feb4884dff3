"""An expand job's ExampleReader gives, round after round, exactly ``select_examples``'s
examples (same rows, same order, same count of other-model rows) while loading only the rows
added or changed since its last round (on SQLite and PostgreSQL via ``database``)."""

from __future__ import annotations

import numpy as np
import pytest

from db.engine import Database
from db.models import CmpRecord, CmpStatus, Provenance
from db.repository import cmps as repo
from db.repository import generalize as queries
from server.jobs.gpr_examples import ExampleReader, ExampleSelection, select_examples
from server.learning.generalize import GOAL_OFFSET_2D
from server.learning.tp import TorquePrimitive
from tests.api.test_generalize import ROBOT, SHAPE, exact_gains, seed
from tests.utils import circle_queries, synthetic_learned_cmp


def _same(ours: ExampleSelection, reference: ExampleSelection) -> None:
    assert ours.other_model == reference.other_model
    assert len(ours.examples) == len(reference.examples)
    for a, b in zip(ours.examples, reference.examples, strict=True):
        assert a.tp is not None and b.tp is not None
        np.testing.assert_array_equal(a.c, b.c)
        np.testing.assert_array_equal(a.dmp.w, b.dmp.w)
        np.testing.assert_array_equal(a.tp.w, b.tp.w)


def test_the_reader_follows_every_change_and_loads_only_what_changed(
    database: Database, monkeypatch: pytest.MonkeyPatch
) -> None:
    loaded: list[int] = []
    by_id = queries.learned_cmps_by_id

    def spy(session, **kwargs):  # type: ignore[no-untyped-def]
        rows = by_id(session, **kwargs)
        loaded.append(len(rows))
        return rows

    monkeypatch.setattr(queries, "learned_cmps_by_id", spy)
    ids = seed(database, circle_queries(4))
    reader = ExampleReader(database, robot=ROBOT, space=GOAL_OFFSET_2D)

    def check(expected_loaded: int, expected_examples: int) -> None:
        loaded.clear()
        ours = reader.select()
        assert sum(loaded) == expected_loaded
        _same(ours, select_examples(database, robot=ROBOT, space=GOAL_OFFSET_2D))
        assert len(ours.examples) == expected_examples

    check(expected_loaded=4, expected_examples=4)
    check(expected_loaded=0, expected_examples=4)  # nothing changed: nothing loaded
    seed(database, [[0.02, 0.01], [0.0, 0.03]])
    check(expected_loaded=2, expected_examples=6)
    with database.transaction() as session:
        record = session.get(CmpRecord, ids[1])
        assert record is not None
        relearned = synthetic_learned_cmp([0.09, 0.09], **SHAPE).tp
        assert isinstance(relearned, TorquePrimitive)
        repo.set_learned_state(
            session, cmp_id=ids[1], expected_version=record.version, tp=relearned,
            gains=exact_gains(), e_p=0.02, mean_error_m=2e-4, status=CmpStatus.LEARNED,
        )  # fmt: skip
        other = session.get(CmpRecord, ids[2])
        assert other is not None and other.gains is not None
        other.gains = {**other.gains, "model_sha256": "b" * 64}  # learned on another model
        repo.delete_cmp(session, cmp_id=ids[3])
        repo.create_cmp(
            session, robot=ROBOT, name="untrained", cmp=synthetic_learned_cmp([0.0, 0.0], **SHAPE),
            query_space="goal_offset", provenance=Provenance.ZERO,
        )  # fmt: skip
    # the relearned row and the other-model row are loaded again; the deleted one dropped
    check(expected_loaded=2, expected_examples=4)
    assert reader.select().other_model == 1
