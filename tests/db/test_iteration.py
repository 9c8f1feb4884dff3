"""The job_iterations row contract (db.iteration): one trajectory type, one list of metrics."""

from __future__ import annotations

import math

import pytest

from db.iteration import METRIC_FIELDS, IterationMetrics, IterationTrajectory
from server.learning.errors import InvalidInputError
from tests.utils import iteration_trajectory

N, NQ, N_BASIS = 5, 4, 10


def _trajectory(seed: int = 0, **extra: object) -> dict:
    # the check execution that ended learning: met, the TP fixed, converged
    fields = {"tp_tau_s": 0.4, "tp_alpha_s": 3.0, "met": True, "learned": False, "converged": True}
    return iteration_trajectory(seed, n=N, nq=NQ, n_basis=N_BASIS, **{**fields, **extra})


def test_trajectory_round_trips_exactly() -> None:
    data = _trajectory(contact_force_n=[0.0, 1.5, 2.0, 0.0, 0.0])
    value = IterationTrajectory.from_dict(data)
    assert value.to_dict() == data  # every key, every float bit for bit
    assert IterationTrajectory.from_dict(value.to_dict()).to_dict() == data
    assert "contact_points_m" not in value.to_dict()  # optional keys only when present


def test_trajectory_reads_older_rows() -> None:
    """Rows written before ``tp_executed_w``, ``learned`` and ``converged`` existed."""
    old = _trajectory()
    for key in ("tp_executed_w", "learned", "converged"):
        del old[key]
    value = IterationTrajectory.from_dict(old)
    assert value.tp_executed_w is None and value.learned
    assert value.converged  # "met" stood for the learned execution then
    # the keys resume reads (server.jobs.execute._last_tp) stay where they were
    assert value.to_dict()["tp_tau_s"] == 0.4 and value.to_dict()["tp_alpha_s"] == 3.0


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"positions_m": [[0.0] * 3] * (N - 1)}, "trajectory.positions_m"),  # one short
        ({"contact_force_n": [0.0] * (N + 1)}, "trajectory.contact_force_n"),
        ({"qpos": [[math.nan] * NQ] * N}, "trajectory.qpos"),
        ({"tp_tau_s": 0.0}, "trajectory.tp_tau_s"),
    ],
)
def test_trajectory_refuses_a_bad_value(change: dict, field: str) -> None:
    with pytest.raises(InvalidInputError, match=field):
        IterationTrajectory.from_dict(_trajectory(**change))
    missing = _trajectory()
    del missing["desired_m"]
    with pytest.raises(InvalidInputError, match=r"trajectory\.desired_m"):
        IterationTrajectory.from_dict(missing)


def test_metrics_round_trip_and_default_contact_force() -> None:
    given = {"e_p": 1.0, "mean_error_m": 1e-3, "max_error_m": 2e-3, "final_error_m": 5e-4}
    metrics = IterationMetrics.from_dict({**given, "peak_torque_nm": 3.0})
    assert metrics.to_dict() == {**given, "peak_torque_nm": 3.0, "peak_contact_force_n": 0.0}
    assert tuple(metrics.to_dict()) == METRIC_FIELDS
    with pytest.raises(InvalidInputError, match=r"metrics\.peak_torque_nm"):
        IterationMetrics.from_dict(given)


def test_every_reader_of_a_row_carries_the_metric_fields() -> None:
    """The columns, the API's rows and SSE events, and the client's event: the same names as
    ``IterationMetrics`` (the mapping needs its columns and the schemas their own fields,
    so each spells them; this holds them to the one list)."""
    from db.models import JobIterationRecord
    from server.api.schemas.jobs import JobIterationMetrics
    from server.client.events import IterationEvent

    row_keys = ("iteration", "query_index", "query_iteration")
    columns = set(JobIterationRecord.__table__.columns.keys())
    assert set(METRIC_FIELDS) <= columns
    assert set(JobIterationMetrics.model_fields) == {*row_keys, *METRIC_FIELDS}
    assert set(IterationEvent.__dataclass_fields__) == {"id", *row_keys, *METRIC_FIELDS}
