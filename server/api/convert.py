"""Rows -> public schemas (the only place that knows both shapes)."""

from __future__ import annotations

from db.models import CmpRecord
from server.api.schemas.cmps import CmpPublic, DmpModel, FitModel, TpModel
from server.api.schemas.transfer import SCHEMA_VERSION, CmpExport


def cmp_public(record: CmpRecord) -> CmpPublic:
    return CmpPublic.model_construct(
        # model_construct skips re-validation: every column was validated when written.
        id=record.id,
        robot=record.robot,
        name=record.name,
        query_space=record.query_space,
        query=record.query,
        status=record.status,
        provenance=record.provenance,
        version=record.version,
        dmp=DmpModel.model_construct(**record.dmp),
        fit=None if record.fit is None else FitModel.model_construct(**record.fit),
        tp=None if record.tp is None else TpModel.model_construct(**record.tp),
        gains=record.gains,
        e_p=record.e_p,
        mean_error_m=record.mean_error_m,
        source_job_id=record.source_job_id,
        start_qpos=record.start_qpos,
        metadata=record.meta,
        created_at=record.created_at,
        updated_at=record.updated_at,
    )


def cmp_export(record: CmpRecord) -> CmpExport:
    return CmpExport(
        schema_version=SCHEMA_VERSION,
        robot=record.robot,
        name=record.name,
        query_space=record.query_space,
        query=record.query,
        dmp=DmpModel(**record.dmp),
        fit=None if record.fit is None else FitModel(**record.fit),
        tp=None if record.tp is None else TpModel(**record.tp),
        gains=record.gains,
        e_p=record.e_p,
        mean_error_m=record.mean_error_m,
        status=record.status,  # type: ignore[arg-type]
        provenance=record.provenance,  # type: ignore[arg-type]
        metadata=record.meta,
        start_qpos=record.start_qpos,
    )
