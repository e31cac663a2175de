"""The rules of jobs: what each kind needs before it may be queued, cancelling, reading.

A job is created in the request's transaction and enqueued only once that transaction has
committed (`on_commit`), so a worker never receives an id it cannot read.
"""

from __future__ import annotations

import logging
import uuid
from collections.abc import Sequence

from sqlalchemy.orm import Session

from ssts_engine import SstsError

from ..auth.models import Organisation
from ..calibrations.repository import CalibrationRepository
from ..db.base import utcnow
from ..db.engine import on_commit
from ..surgeries.models import Surgery
from ..surgeries.service import get_surgery
from ..trained_models.repository import ModelRepository
from .errors import (
    CalibrationNotFound,
    JobAlreadyFinished,
    JobInputMissing,
    JobNotFound,
    JobParamsInvalid,
    ModelNotFound,
)
from .models import Job
from .params import (
    AnyParams,
    CalibrateParams,
    PipelineParams,
    SegmentParams,
    TrainParams,
    check_frames,
    parse_params,
)
from .queue import JobQueue
from .repository import JobRepository

log = logging.getLogger("ssts.jobs")


def create_job(
    session: Session,
    queue: JobQueue,
    organisation: Organisation,
    surgery_id: uuid.UUID,
    kind: str,
    raw_params: dict[str, object],
    max_attempts: int,
) -> Job:
    """Queue a job of `kind` on the surgery.

    Raises:
        SurgeryNotFound: not the organisation's surgery.
        JobParamsInvalid: bad params (or frames outside the video).
        JobInputMissing: what the job needs is not there yet; the detail says what to run first.
        CalibrationNotFound, ModelNotFound: a `calibration_id` / `model_id` not of this surgery.
    """
    surgery = get_surgery(session, organisation, surgery_id)
    params = parse_params(kind, dict(raw_params))
    _check_inputs(session, surgery, params)
    job = JobRepository(session).add(
        Job(
            surgery_id=surgery.id,
            kind=kind,
            params=params.model_dump(mode="json"),
            status="queued",
            message="queued",
            max_attempts=max_attempts,
        )
    )
    job_id = job.id
    on_commit(session, lambda: enqueue(queue, job_id))
    return job


def enqueue(queue: JobQueue, job_id: uuid.UUID) -> None:
    try:
        queue.enqueue(job_id)
    except Exception:
        # The row is committed: a worker's reaper re-enqueues a queued job nobody picked up.
        log.exception("could not enqueue job %s; the reaper will enqueue it again", job_id)


def get_job(session: Session, organisation: Organisation, job_id: uuid.UUID) -> Job:
    job = JobRepository(session).get_for_org(organisation.id, job_id)
    if job is None:
        raise JobNotFound(f"no job {job_id} in organisation {organisation.name!r}")
    return job


def list_jobs(
    session: Session, organisation: Organisation, surgery_id: uuid.UUID, limit: int, offset: int
) -> tuple[Sequence[Job], int]:
    surgery = get_surgery(session, organisation, surgery_id)
    repo = JobRepository(session)
    return repo.page(surgery.id, limit, offset), repo.count(surgery.id)


def cancel_job(session: Session, organisation: Organisation, job_id: uuid.UUID) -> Job:
    """A queued job is cancelled at once (it never starts); a running one stops at its next progress step.

    Raises:
        JobNotFound, JobAlreadyFinished.
    """
    job = get_job(session, organisation, job_id)
    repo = JobRepository(session)
    now = utcnow()
    cancelled = repo.update_if(
        job.id,
        Job.status == "queued",
        status="cancelled",
        cancel_requested=True,
        finished_at=now,
        message="cancelled before it started",
    )
    if not cancelled and not repo.update_if(
        job.id, Job.status == "running", cancel_requested=True, message="cancel requested"
    ):
        session.refresh(job)
        raise JobAlreadyFinished(f"job {job.id} has already {job.status}; there is nothing to cancel")
    session.refresh(job)
    return job


def _check_inputs(session: Session, surgery: Surgery, params: AnyParams) -> None:
    video, joints = surgery.upload("video"), surgery.upload("joints")
    base = f"/v1/surgeries/{surgery.id}"
    if isinstance(params, CalibrateParams | PipelineParams):
        missing = [what for what, upload in (("video", video), ("joints", joints)) if upload is None]
        if missing:
            names = " and ".join("a video" if m == "video" else "a joint log" for m in missing)
            routes = " and ".join(f"PUT {base}/{m}" for m in missing)
            them = "them" if len(missing) > 1 else "it"
            raise JobInputMissing(f"calibration needs {names}: upload {them} first ({routes})")
    if video is None:
        raise JobInputMissing(f"the surgery has no video: upload it first (PUT {base}/video)")
    frame_count = int(video.info["frame_count"])
    if isinstance(params, CalibrateParams):
        _check_frames(params.frames, frame_count, "frames")
    elif isinstance(params, PipelineParams):
        _check_frames(params.calibrate.frames, frame_count, "calibrate.frames")
        _check_frames(params.segment.frames, frame_count, "segment.frames")
    elif isinstance(params, TrainParams):
        calibrations = CalibrationRepository(session)
        if params.calibration_id is not None:
            if calibrations.get(surgery.id, params.calibration_id) is None:
                raise CalibrationNotFound(f"surgery {surgery.id} has no calibration {params.calibration_id}")
        else:
            latest = calibrations.latest(surgery.id)
            if latest is None:
                raise JobInputMissing(
                    "training needs a calibration's labels and the surgery has none: run a calibrate job first "
                    f"(POST {base}/jobs with kind 'calibrate')"
                )
            params.calibration_id = latest.id
    elif isinstance(params, SegmentParams):
        _check_frames(params.frames, frame_count, "frames")
        models = ModelRepository(session)
        if params.model_id is not None:
            if models.get(surgery.id, params.model_id) is None:
                raise ModelNotFound(f"surgery {surgery.id} has no model {params.model_id}")
        else:
            latest_model = models.latest(surgery.id)
            if latest_model is None:
                raise JobInputMissing(
                    "segmentation needs a trained model and the surgery has none: run a train job first "
                    f"(POST {base}/jobs with kind 'train'), or a pipeline"
                )
            params.model_id = latest_model.id


def _check_frames(frames: list[int] | str | None, frame_count: int, field: str) -> None:
    if frames is None:
        return
    try:
        check_frames(frames, frame_count)
    except SstsError as exc:
        raise JobParamsInvalid(
            f"params.{field}: {exc}", errors=[{"field": f"params.{field}", "message": str(exc), "type": "frames"}]
        ) from exc
