"""The closed vocabularies are spelled once (db.vocabulary); every other spelling is its."""

from __future__ import annotations

import re
from pathlib import Path
from typing import get_args

import pytest

from db import vocabulary as v
from server.api.schemas.access import RoleName
from server.api.schemas.cmps import CmpStatusName, ProvenanceName
from server.api.schemas.jobs import JobStatusName, QueryResultPublic
from server.learning import expansion


@pytest.mark.parametrize(
    ("literal", "enum"),
    [
        (CmpStatusName, v.CmpStatus),
        (ProvenanceName, v.Provenance),
        (JobStatusName, v.JobStatus),
        (QueryResultPublic.model_fields["outcome"].annotation, v.ExpandOutcome),
        (RoleName, v.Role),
    ],
)
def test_the_api_literals_are_the_enum_values(literal: object, enum: type) -> None:
    assert get_args(literal) == tuple(member.value for member in enum)


def test_the_learning_core_provenances_are_known() -> None:
    """expansion.py spells three as strings (the pure core imports no db); the other two
    come from outside the simulation's learning (an import, a hardware job)."""
    spelled = {
        expansion.PROVENANCE_ZERO,
        expansion.PROVENANCE_GENERALIZED,
        expansion.PROVENANCE_LEARNED_FROM_GENERALIZED,
    }
    assert spelled == set(v.Provenance) - {v.Provenance.IMPORTED, v.Provenance.LEARNED_ON_HARDWARE}


def test_job_statuses_split_into_active_and_finished() -> None:
    assert set(v.JobStatus) == v.ACTIVE_JOB_STATUSES | v.FINISHED_JOB_STATUSES
    assert not v.ACTIVE_JOB_STATUSES & v.FINISHED_JOB_STATUSES
    # interrupted is finished (the stream ends) but not terminal: resume continues it
    assert {v.JobStatus.INTERRUPTED} == v.FINISHED_JOB_STATUSES - v.TERMINAL_JOB_STATUSES


def test_the_readme_lists_the_job_transitions_as_the_table_has_them() -> None:
    """README.md's "Job statuses" lists JOB_TRANSITIONS: one bullet per status that may
    change, and the final ones in its first sentence."""
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    section = readme.split("## Job statuses", 1)[1].split("\n## ", 1)[0]
    listed = {
        v.JobStatus(start): {v.JobStatus(name) for name in re.findall(r"`(\w+)`", targets)}
        for start, targets in re.findall(r"^- `(\w+)` → (.+)$", section, re.M)
    }
    final = {v.JobStatus(name) for name in re.findall(r"`(\w+)`", section.split(" are final")[0])}
    assert listed == {start: set(to) for start, to in v.JOB_TRANSITIONS.items() if to}
    assert final == v.TERMINAL_JOB_STATUSES == {s for s, to in v.JOB_TRANSITIONS.items() if not to}
