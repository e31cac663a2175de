"""`/v1/surgeries`: create, read, list and delete surgeries; upload their video and joint log."""

from __future__ import annotations

import asyncio
import json
import uuid
from collections.abc import Callable
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Request, Response, status
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from ssts_engine import Camera

from ..auth.deps import CurrentOrg
from ..auth.errors import TokenInvalid, TokenMissing
from ..auth.models import Organisation
from ..client_text import json_path, unstorable_text
from ..deps import MAX_OFFSET, RuntimeDep, SessionDep, StorageDep
from ..errors import (
    STREAMED_UPLOAD_PROBLEMS,
    InvalidRequest,
    PayloadTooLarge,
    ProblemError,
    RequestBodyTimeout,
    body_error_detail,
    problem_responses,
)
from ..routing import CommittingRoute, read_in_one_hop
from ..streaming import UploadBody, UploadTurn, stage, upload_body_schema
from . import service
from .errors import JOINT_LOG_PROBLEMS, VIDEO_PROBLEMS, SurgeryDescriptionInvalid, SurgeryNotFound, UploadNotFound
from .schemas import JointLogUpload, SurgeryCreated, SurgeryOut, SurgeryPage, SurgerySettings, VideoUpload

router = APIRouter(route_class=CommittingRoute, prefix="/v1/surgeries", tags=["surgeries"])
# The routes that stream a body into storage, which check their own limits as it streams
# (server/streaming.py); the others have the framework's.
uploads_router = APIRouter(route_class=CommittingRoute, prefix="/v1/surgeries", tags=["surgeries"])

# A description is a few kB; its limit keeps a runaway body out of memory.
DESCRIPTION_MAX_BYTES = 1024 * 1024

_DESCRIPTION_EXAMPLE: dict[str, Any] = {
    "name": "porcine-07",
    "camera": {"width": 760, "height": 570, "fx": 560.0, "fy": 560.0, "cx": 383.0, "cy": 281.0},
    "robot": {
        "arms": [
            {
                "name": "left",
                "base_pose": [[1, 0, 0, -7.0], [0, 1, 0, 4.0], [0, 0, 1, 2.0], [0, 0, 0, 1]],
                "diameter_mm": 3.2,
                "bending_length_mm": 16.0,
                "tip_length_mm": 6.0,
                "joints": {"rotation": "left.rotation", "insertion": "left.translation", "bending": "left.bending"},
            }
        ]
    },
    "hand_eye_guess": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1.5], [0, 0, 0, 1]],
}


def _errors(*errors: type[ProblemError]) -> dict[int | str, dict[str, Any]]:
    return problem_responses(TokenMissing, TokenInvalid, InvalidRequest, *errors)


async def _description_text(request: Request) -> bytes:
    """The body, read before the token check: a route holds no database connection while its body
    streams in (server/limits.py). FastAPI's body limit (`DESCRIPTION_MAX_BYTES`) cuts it as it is read."""
    return await request.body()




def _check_description(text: bytes) -> None:
    """Refuse what the engine's parser would fail on rather than refuse, naming the field.

    Raises:
        SurgeryDescriptionInvalid: JSON that is not UTF-8, nests too deep or has a number of too many
            digits (`$`); a string that cannot be stored (its path).
    """
    try:
        doc = json.loads(text)
    except json.JSONDecodeError:
        return  # the engine's parser says where
    except (ValueError, RecursionError) as exc:
        raise SurgeryDescriptionInvalid(body_error_detail(exc).replace("JSON body", "description"), field="$") \
            from exc
    found = unstorable_text(doc)
    if found is not None:
        location, why = found
        field = json_path(location)
        raise SurgeryDescriptionInvalid(f"{field}: {why}", field=field)


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    summary="Create a surgery from its description",
    description="The body is the surgery description JSON of docs/surgery-format.md, checked by the engine's parser.",
    responses=_errors(SurgeryDescriptionInvalid, PayloadTooLarge, RequestBodyTimeout),
    max_body_size=DESCRIPTION_MAX_BYTES,
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {
                "application/json": {
                    "schema": {"type": "object", "description": "A surgery description (docs/surgery-format.md)."},
                    "examples": {"one arm": {"value": _DESCRIPTION_EXAMPLE}},
                }
            },
        }
    },
)
async def create_surgery(
    text: Annotated[bytes, Depends(_description_text)], org: CurrentOrg, session: SessionDep
) -> SurgeryCreated:
    # Read by us, not by FastAPI: the engine's parser is the one judge of the document.
    await run_in_threadpool(_check_description, text)
    surgery = await run_in_threadpool(service.create_surgery, session, org, text)
    return SurgeryCreated(id=surgery.id, name=surgery.name, created_at=surgery.created_at)


@router.get("", summary="List the organisation's surgeries, newest first", responses=_errors())
def list_surgeries(
    org: CurrentOrg,
    session: SessionDep,
    limit: Annotated[int, Query(ge=1, le=100, description="Surgeries per page.")] = 20,
    offset: Annotated[int, Query(ge=0, le=MAX_OFFSET, description="Surgeries to skip.")] = 0,
) -> SurgeryPage:
    items, total = service.list_surgeries(session, org, limit, offset)
    return SurgeryPage(items=[SurgeryOut.of(s) for s in items], total=total, limit=limit, offset=offset)


@router.get("/{surgery_id}", summary="A surgery with its uploads", responses=_errors(SurgeryNotFound))
def get_surgery(surgery_id: uuid.UUID, org: CurrentOrg, session: SessionDep) -> SurgeryOut:
    return SurgeryOut.of(service.get_surgery(session, org, surgery_id))


@router.patch(
    "/{surgery_id}",
    summary="Change a surgery's settings (auto_retrain_after)",
    description="Only the fields given change; the description and uploads do not change here.",
    responses=_errors(SurgeryNotFound),
)
def update_surgery(
    surgery_id: uuid.UUID, changes: SurgerySettings, org: CurrentOrg, session: SessionDep
) -> SurgeryOut:
    return SurgeryOut.of(service.update_settings(session, org, surgery_id, changes.model_dump(exclude_unset=True)))


@router.delete(
    "/{surgery_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    summary="Delete a surgery, its uploads, jobs, results and files",
    responses=_errors(SurgeryNotFound),
)
def delete_surgery(surgery_id: uuid.UUID, org: CurrentOrg, session: SessionDep, storage: StorageDep) -> Response:
    service.delete_surgery(session, storage, org, surgery_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@uploads_router.put(
    "/{surgery_id}/video",
    summary="Upload (or replace) the surgery's video, or a zip or tar of its numbered frames",
    description=(
        "Streamed to storage, then decoded whole: its frame size must be the camera's, and a stored joint "
        "log must span its frames. A zip or tar (or .tar.gz) of numbered PNG/JPEG frames, told by its "
        "content, is made a lossless video first (FFV1 in Matroska: it decodes to exactly the frames' "
        "pixels), frame i being the i-th in order of the number in its name, at i / fps seconds. A refused "
        "upload leaves nothing stored."
    ),
    responses=_errors(
        SurgeryNotFound, *VIDEO_PROBLEMS, *STREAMED_UPLOAD_PROBLEMS,
    ),
    openapi_extra=upload_body_schema("video (MP4, MKV, ...) or zip/tar of numbered PNG/JPEG frames"),
)
async def put_video(
    surgery_id: uuid.UUID,
    request: Request,
    org: CurrentOrg,
    _: UploadTurn,
    session: SessionDep,
    runtime: RuntimeDep,
    fps: Annotated[
        float | None,
        Query(
            gt=0,
            le=1000,
            description=(
                f"Frames per second of a frame archive (default {service.DEFAULT_ARCHIVE_FPS:g}): frame i is at "
                "i / fps seconds. Not with a video, whose container has the timestamps."
            ),
        ),
    ] = None,
) -> VideoUpload:
    camera = await _before_streaming(session, org, surgery_id)
    settings = runtime.settings
    body = UploadBody(request, limit=settings.max_upload_bytes, chunk_bytes=settings.upload_chunk_bytes, what="video")
    staged = await stage(runtime.storage, body)
    video: service.StagedVideo | None = None
    try:
        # The check reads the file while its bytes go to disk: the commit's fsync is then short.
        # Both finish before anything is discarded.
        checked, synced = await asyncio.gather(
            run_in_threadpool(
                service.stage_video, runtime.storage, staged, body.meta, camera, fps, settings.max_upload_bytes,
                settings.video_check,
            ),
            run_in_threadpool(staged.sync),
            return_exceptions=True,
        )
        for outcome in (checked, synced):
            if isinstance(outcome, BaseException):
                raise outcome
        assert isinstance(checked, service.StagedVideo)
        video = checked
        upload = await run_in_threadpool(
            service.attach_video, session, runtime.storage, org, surgery_id, video, body.meta
        )
    finally:
        # After a commit the staging file has become the stored file, and this does nothing.
        staged.discard()
        if video is not None:
            video.staged.discard()
    return VideoUpload.of(upload)


@uploads_router.put(
    "/{surgery_id}/joints",
    summary="Upload (or replace) the surgery's joint log CSV",
    description=(
        "Parsed against the surgery's robot description (docs/surgery-format.md, 'The joint log'); with a "
        "video, it must span every frame. A refused upload leaves nothing stored."
    ),
    responses=_errors(
        SurgeryNotFound, *JOINT_LOG_PROBLEMS, *STREAMED_UPLOAD_PROBLEMS,
    ),
    openapi_extra=upload_body_schema("joint log CSV"),
)
async def put_joints(
    surgery_id: uuid.UUID, request: Request, org: CurrentOrg, _: UploadTurn, session: SessionDep,
    runtime: RuntimeDep,
) -> JointLogUpload:
    await _before_streaming(session, org, surgery_id)
    settings = runtime.settings
    body = UploadBody(
        request, limit=settings.max_joint_log_bytes, chunk_bytes=settings.upload_chunk_bytes, what="joint log"
    )
    staged = await stage(runtime.storage, body)
    try:
        upload = await run_in_threadpool(
            service.attach_joints, session, runtime.storage, org, surgery_id, staged, body.meta
        )
    finally:
        staged.discard()
    return JointLogUpload.of(upload)


def _upload_deleter(kind: str) -> Callable[..., Response]:
    def delete(surgery_id: uuid.UUID, org: CurrentOrg, session: SessionDep, storage: StorageDep) -> Response:
        service.delete_upload(session, storage, org, surgery_id, kind)
        return Response(status_code=status.HTTP_204_NO_CONTENT)

    delete.__name__ = f"delete_{kind}"  # the OpenAPI operation's id
    return delete


for _kind, _what in (("video", "video"), ("joints", "joint log")):
    router.add_api_route(
        f"/{{surgery_id}}/{_kind}", _upload_deleter(_kind), methods=["DELETE"],
        status_code=status.HTTP_204_NO_CONTENT, summary=f"Remove the surgery's {_what}",
        responses=_errors(SurgeryNotFound, UploadNotFound),
    )


async def _before_streaming(session: Session, org: Organisation, surgery_id: uuid.UUID) -> Camera:
    """Refuse an unknown surgery before reading a byte of the body, then end the read transaction:
    no connection should sit idle in a transaction while a large body streams in. The camera
    is what a frame archive is checked against before it is decoded."""
    return await read_in_one_hop(session, service.surgery_camera, org, surgery_id)
