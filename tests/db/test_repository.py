"""Repository functions on both backends: exact storage, validation, optimistic concurrency."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sqlalchemy import select
from sqlalchemy.exc import StatementError

from db.engine import Database
from db.errors import RecordNotFoundError, StaleVersionError
from db.models import CmpRecord, CmpStatus, Provenance
from db.repository import cmp_queries as queries
from db.repository import cmps as repo
from db.repository.robots import ensure_robot
from server.learning.cmp import Cmp
from server.learning.dmp import Dmp
from server.learning.errors import InvalidInputError
from server.learning.tp import TorquePrimitive

ROBOT = "arm4"
DOF = 4


def _cmp(seed: int, query=(0.1, 0.0), *, with_tp: bool = False) -> Cmp:
    rng = np.random.default_rng(seed)
    # Awkward float64 values: subnormal, 1/3, 0.1 and wide exponents must survive exactly
    # (up to 1e8: a DMP refuses forcing weights beyond 1e9).
    w = rng.normal(size=(3, 10)) * 10.0 ** rng.integers(-200, 8, size=(3, 10))
    w[0, :4] = [5e-324, 1.0 / 3.0, 0.1, -0.0]
    dmp = Dmp(w=w, y0=rng.normal(size=3), g=rng.normal(size=3), tau_s=1.0 + rng.random())
    tp = TorquePrimitive(w=rng.normal(size=(DOF, 8)), tau_s=dmp.tau_s) if with_tp else None
    return Cmp(dmp=dmp, tp=tp, c=np.array(query), metadata={"seed": seed})


def _create(database: Database, cmp: Cmp, **kwargs) -> int:
    args = {"robot": ROBOT, "name": "reach", "query_space": "goal_offset"}
    args["provenance"] = Provenance.ZERO
    args.update(kwargs)
    with database.transaction() as session:
        ensure_robot(session, name=ROBOT, dof=DOF, joint_names=[f"j{i}" for i in range(DOF)])
        return repo.create_cmp(session, cmp=cmp, **args).id


def test_stored_cmp_reads_back_bit_exact(database: Database) -> None:
    original = _cmp(1, with_tp=True)
    cmp_id = _create(database, original, status=CmpStatus.LEARNED, gains={"kp_n_per_m": 500.0})
    with database.read() as session:
        record = queries.get_cmp(session, cmp_id=cmp_id)
        back = repo.cmp_value(record)
        assert (record.version, record.status, record.provenance) == (1, "learned", "zero")
    assert back.dmp.w.tobytes() == original.dmp.w.tobytes()  # bit for bit, -0.0 included
    assert back.tp is not None and original.tp is not None
    assert back.tp.w.tobytes() == original.tp.w.tobytes()
    assert back.c.tolist() == [0.1, 0.0] and back.metadata == {"seed": 1}
    assert back.dmp.to_dict() == original.dmp.to_dict()


def test_a_learned_row_is_a_gpr_example_in_the_space_of_its_column(database: Database) -> None:
    """db.repository.generalize.learned_example: the one row -> GPR example conversion."""
    from db.repository import generalize

    tagged = Cmp(**{**_cmp(1, with_tp=True).__dict__, "metadata": {"query_space": "other"}})
    cmp_id = _create(database, tagged, status=CmpStatus.LEARNED)
    with database.read() as session:
        (record,) = generalize.learned_cmps(session, robot=ROBOT, query_space="goal_offset")
        assert record.id == cmp_id
        assert (
            generalize.learned_cmps(session, robot=ROBOT, query_space="goal_offset", query_dim=3)
            == []
        )
        example = generalize.learned_example(record, 4)
        assert example.metadata == {}  # the column is the authority, not the stale tag
        assert example.tp is not None and example.c.tolist() == [0.1, 0.0]
        record.tp = None  # what a hand-edited row could hold
        with pytest.raises(InvalidInputError, match=r"examples\[4\]\.tp"):
            generalize.learned_example(record, 4)
        session.rollback()


def test_query_dimension_is_fixed_per_robot_and_space(database: Database) -> None:
    _create(database, _cmp(1, (0.1, 0.0)))
    with pytest.raises(InvalidInputError) as error:
        _create(database, _cmp(2, (0.1, 0.0, 1.0)))
    assert error.value.field == "query"
    # Another space may have another dimension.
    _create(database, _cmp(3, (0.1, 0.0, 1.0)), query_space="offset_duration")
    with database.read() as session:
        assert queries.query_space_dim(session, robot=ROBOT, query_space="goal_offset") == 2
        assert queries.query_space_dim(session, robot=ROBOT, query_space="offset_duration") == 3


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"e_p": math.inf}, "e_p"),
        ({"mean_error_m": math.nan}, "mean_error_m"),
        ({"e_p": -1.0}, "e_p"),
        ({"gains": {"kp_n_per_m": math.nan}}, "gains"),
        ({"status": CmpStatus.LEARNED}, "tp"),  # learned without a TP
        ({"query_space": "Goal Offset"}, "query_space"),
        ({"name": "   "}, "name"),
    ],
)
def test_invalid_values_are_refused_before_writing(database: Database, kwargs, field) -> None:
    with pytest.raises(InvalidInputError) as error:
        _create(database, _cmp(1), **kwargs)
    assert error.value.field == field
    with database.read() as session:
        assert queries.list_cmps(session)[1] == 0


def test_metadata_with_nan_and_tp_of_wrong_joint_count_are_refused(database: Database) -> None:
    bad_metadata = Cmp(dmp=_cmp(1).dmp, tp=None, c=np.array([0.1, 0.0]), metadata={"x": math.nan})
    with pytest.raises(InvalidInputError, match="NaN") as error:
        _create(database, bad_metadata)
    assert error.value.field == "metadata"
    wrong_tp = TorquePrimitive(w=np.zeros((DOF + 1, 8)), tau_s=1.0)
    with pytest.raises(InvalidInputError) as error:
        _create(database, Cmp(dmp=_cmp(1).dmp, tp=wrong_tp, c=np.array([0.1, 0.0])))
    assert error.value.field == "tp.w"


def test_the_engine_refuses_to_serialize_nan_even_past_validation(database: Database) -> None:
    # The last guard: a row built by hand, bypassing every check, still cannot store NaN.
    with database.transaction() as session:
        ensure_robot(session, name=ROBOT, dof=DOF, joint_names=["a", "b", "c", "d"])
    with (
        pytest.raises((ValueError, StatementError), match="JSON compliant"),
        database.transaction() as session,
    ):
        session.add(
            CmpRecord(
                robot=ROBOT,
                name="bad",
                query_space="custom",
                query_dim=1,
                query=[math.nan],
                dmp=_cmp(1).dmp.to_dict(),
                provenance="zero",
            )
        )
    with database.read() as session:
        assert session.scalars(select(CmpRecord)).all() == []


def test_unknown_robot_and_id(database: Database) -> None:
    with pytest.raises(RecordNotFoundError), database.transaction() as session:
        repo.create_cmp(
            session,
            robot="nope",
            name="x",
            cmp=_cmp(1),
            query_space="custom",
            provenance=Provenance.ZERO,
        )
    with pytest.raises(RecordNotFoundError), database.read() as session:
        queries.get_cmp(session, cmp_id=12345)


def test_update_checks_version_and_increments_it(database: Database) -> None:
    cmp_id = _create(database, _cmp(1))
    with database.transaction() as session:
        record = repo.update_cmp(session, cmp_id=cmp_id, expected_version=1, name="renamed")
        assert record.version == 2
    with pytest.raises(StaleVersionError) as error, database.transaction() as session:
        repo.update_cmp(session, cmp_id=cmp_id, expected_version=1, name="lost update")
    assert (error.value.expected, error.value.actual) == (1, 2)
    with database.read() as session:
        record = queries.get_cmp(session, cmp_id=cmp_id)
        assert (record.name, record.version) == ("renamed", 2)


def test_concurrent_update_of_one_version_lets_only_one_win(database: Database) -> None:
    # Both sessions hold the row at version 1; the first commits version 2. The second
    # still holds version 1 in memory, so the pre-check passes and its flush issues
    # UPDATE ... WHERE version = 1, which matches no row: the mapper's StaleDataError,
    # reported as StaleVersionError with actual=None (the pre-check would report 2).
    cmp_id = _create(database, _cmp(1))
    first, second = database.read(), database.read()
    try:
        stale = queries.get_cmp(second, cmp_id=cmp_id)
        second.commit()  # end the read transaction; expire_on_commit=False keeps version 1
        repo.update_cmp(first, cmp_id=cmp_id, expected_version=1, name="first")
        first.commit()
        assert stale.version == 1  # the identity map still holds the stale row
        with pytest.raises(StaleVersionError) as error:
            repo.update_cmp(second, cmp_id=cmp_id, expected_version=1, name="second")
        assert (error.value.expected, error.value.actual) == (1, None)
        second.rollback()
    finally:
        first.close()
        second.close()
    with database.read() as session:
        record = queries.get_cmp(session, cmp_id=cmp_id)
        assert (record.name, record.version) == ("first", 2)


def test_a_session_that_rereads_the_row_is_refused_by_the_version_check(
    database: Database,
) -> None:
    # The same interleaving, but the second session's rollback expires its copy, so it
    # reloads version 2 and the pre-check refuses before any UPDATE is issued.
    cmp_id = _create(database, _cmp(1))
    first, second = database.read(), database.read()
    try:
        assert queries.get_cmp(second, cmp_id=cmp_id).version == 1
        repo.update_cmp(first, cmp_id=cmp_id, expected_version=1, name="first")
        first.commit()
        second.rollback()  # expires the loaded object: the next access re-reads the row
        with pytest.raises(StaleVersionError) as error:
            repo.update_cmp(second, cmp_id=cmp_id, expected_version=1, name="second")
        assert (error.value.expected, error.value.actual) == (1, 2)
    finally:
        first.close()
        second.close()
    with database.read() as session:
        record = queries.get_cmp(session, cmp_id=cmp_id)
        assert (record.name, record.version) == ("first", 2)


def test_learned_state_is_stored_with_its_errors(database: Database) -> None:
    cmp_id = _create(database, _cmp(1))
    tp = TorquePrimitive(w=np.full((DOF, 6), 0.25), tau_s=1.0)
    with database.transaction() as session:
        record = repo.set_learned_state(
            session,
            cmp_id=cmp_id,
            expected_version=1,
            tp=tp,
            gains={"kp_n_per_m": 500.0, "kd_ns_per_m": 40.0},
            e_p=0.012,
            mean_error_m=0.0004,
            status=CmpStatus.LEARNED,
        )
        assert record.version == 2
    with database.read() as session:
        record = queries.get_cmp(session, cmp_id=cmp_id)
        assert (record.status, record.e_p, record.mean_error_m) == ("learned", 0.012, 0.0004)
        assert record.tp == tp.to_dict()


def test_list_filters_pages_and_counts(database: Database) -> None:
    ids = [_create(database, _cmp(seed)) for seed in range(5)]
    with database.transaction() as session:
        repo.set_learned_state(
            session,
            cmp_id=ids[3],
            expected_version=1,
            tp=TorquePrimitive(w=np.zeros((DOF, 4)), tau_s=1.0),
            gains={},
            e_p=0.0,
            mean_error_m=0.0,
            status=CmpStatus.LEARNED,
        )
    with database.read() as session:
        page, count = queries.list_cmps(session, limit=2, offset=1)
        assert [r.id for r in page] == ids[1:3] and count == 5
        learned, count = queries.list_cmps(session, status=CmpStatus.LEARNED)
        assert [r.id for r in learned] == [ids[3]] and count == 1
        keys, count = queries.list_cmp_versions(session, robot=ROBOT, limit=10)
        assert keys == [(i, 2 if i == ids[3] else 1) for i in ids] and count == 5
        assert queries.list_cmps(session, robot="other")[1] == 0


def test_ids_are_not_reused_after_delete(database: Database) -> None:
    first = _create(database, _cmp(1))
    with database.transaction() as session:
        repo.delete_cmp(session, cmp_id=first)
    assert _create(database, _cmp(2)) > first
