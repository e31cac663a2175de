"""The API shapes of jobs."""

from __future__ import annotations

import datetime as dt
import uuid
from typing import Annotated, Any, Literal

from pydantic import BaseModel, Field, PlainValidator

from .kinds import AnyParams, KindName
from .models import Job


def _json_object(value: object) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ValueError("params must be a JSON object")
    return value


class JobCreate(BaseModel):
    kind: KindName = Field(
        description="calibrate, train, segment, pipeline (the three in order) or retrain (train, then segment)."
    )
    # Validated against `kind` by the service, which names each bad field; the schema shows each kind's params.
    params: Annotated[dict[str, Any], PlainValidator(_json_object, json_schema_input_type=AnyParams)] = Field(
        default_factory=dict, description="The kind's params (docs/api.md)."
    )


class JobError(BaseModel):
    message: str = Field(
        description=(
            "What failed and what to do, in one line: the engine's refusal of the input, or, for an unexpected "
            "error, the job id to give the operator (the server's log has the details under it)."
        )
    )


class JobOut(BaseModel):
    id: uuid.UUID
    surgery_id: uuid.UUID
    kind: KindName
    params: dict[str, Any] = Field(description="The params as validated, with defaults filled in.")
    status: Literal["queued", "running", "succeeded", "failed", "cancelled"]
    progress: float = Field(description="0 to 1.")
    phase: str | None = Field(
        description="calibrate, train or segment (a pipeline goes through all three, a retrain the last two)."
    )
    message: str | None = Field(description="What the job is doing now, or did.")
    error: JobError | None
    result: dict[str, Any] | None = Field(
        description="Ids of what it produced: calibration_id, model_id, segmentation_id."
    )
    attempts: int = Field(description="Runs started (a job whose worker died runs again).")
    max_attempts: int
    cancel_requested: bool
    worker: str | None = Field(description="The worker running it, or that ran it last: host:pid:thread.")
    created_at: dt.datetime
    started_at: dt.datetime | None
    finished_at: dt.datetime | None
    heartbeat_at: dt.datetime | None

    @classmethod
    def of(cls, job: Job) -> JobOut:
        error = JobError(message=job.error) if job.error else None
        return cls(
            id=job.id,
            surgery_id=job.surgery_id,
            kind=job.kind,  # type: ignore[arg-type]
            params=job.params,
            status=job.status,  # type: ignore[arg-type]
            progress=job.progress,
            phase=job.phase,
            message=job.message,
            error=error,
            result=job.result,
            attempts=job.attempts,
            max_attempts=job.max_attempts,
            cancel_requested=job.cancel_requested,
            worker=job.worker_id,
            created_at=job.created_at,
            started_at=job.started_at,
            finished_at=job.finished_at,
            heartbeat_at=job.heartbeat_at,
        )


class JobPage(BaseModel):
    items: list[JobOut] = Field(description="Newest first.")
    total: int
    limit: int
    offset: int
