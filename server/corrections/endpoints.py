"""`/v1/surgeries/{id}/corrections`: labellers' masks back in the tools' own formats; the
frames worth correcting next."""

from __future__ import annotations

import uuid
from typing import Annotated

from fastapi import APIRouter, Path, Query, Request, Response, status
from starlette.concurrency import run_in_threadpool

from ssts_engine.frames import MAX_FRAME_COUNT

from ..auth.deps import CurrentOrg
from ..deps import RuntimeDep, SessionDep, StorageDep
from ..errors import STREAMED_UPLOAD_PROBLEMS
from ..routing import CommittingRoute, read_in_one_hop
from ..stored_files import stored_file
from ..streaming import UploadBody, UploadTurn, upload_body_schema
from ..surgeries.deps import CurrentSurgery, surgery_problems
from . import service
from .errors import (
    FORMAT_PROBLEMS,
    CorrectionNotFound,
    CorrectionsEmpty,
    CorrectionsLabelsInvalid,
    CorrectionsNeedVideo,
    SuggestionsNeedSegmentation,
)
from .formats import FORMATS
from .schemas import CorrectionList, CorrectionOut, CorrectionsStored, SuggestedFrames, suggestion_out

router = APIRouter(route_class=CommittingRoute, prefix="/v1/surgeries/{surgery_id}", tags=["corrections"])
# The PUT reads its own body with its own limit (SSTS_MAX_CORRECTIONS_BYTES), as uploads do.
uploads_router = APIRouter(route_class=CommittingRoute, prefix="/v1/surgeries/{surgery_id}", tags=["corrections"])

FormatQuery = Annotated[
    str,
    Query(
        alias="format",
        description="What the file is: " + ", ".join(FORMATS) + " (docs/api.md, 'Corrections').",
        json_schema_extra={"enum": list(FORMATS)},
    ),
]
LabelsQuery = Annotated[
    str | None,
    Query(
        max_length=2000,
        description="The project's label names for the surgery's arms, as `label:arm,label:arm` "
        "(default: labels named as the arms, or `tool` for a one-arm surgery).",
    ),
]
FramePath = Annotated[int, Path(ge=0, lt=MAX_FRAME_COUNT, description="0-based frame index.")]
SourceQuery = Annotated[
    str | None, Query(max_length=100, description="Where the file came from, kept with each correction.")
]


@uploads_router.put(
    "/corrections",
    summary="Store labellers' corrections from a labelling tool's export",
    description=(
        "The body is the file the tool exported (raw, or the `file` field of a multipart body): COCO with masks, "
        "Label Studio's JSON export, CVAT for images 1.1 (annotations.xml, or the zip CVAT writes), CVAT's "
        "Segmentation mask 1.1 zip, or a zip of index PNGs named by frame. Each frame it corrects is stored as "
        "that frame's next version. Frames are matched by our exports' names and ids (`frame_NNNNNN`, "
        "`data.frame`); a file with any entry that matches no frame, an unknown label or a wrong size is "
        "refused whole, and nothing is stored."
    ),
    responses=surgery_problems(
        CorrectionsNeedVideo, CorrectionsLabelsInvalid, CorrectionsEmpty, *STREAMED_UPLOAD_PROBLEMS,
        *FORMAT_PROBLEMS,
    ),
    openapi_extra=upload_body_schema("labelling tool's export"),
)
async def put_corrections_route(
    surgery_id: uuid.UUID,
    request: Request,
    org: CurrentOrg,
    _: UploadTurn,
    session: SessionDep,
    runtime: RuntimeDep,
    fmt: FormatQuery,
    labels: LabelsQuery = None,
    source: SourceQuery = None,
) -> CorrectionsStored:
    mapping = service.labels_mapping(labels)
    await read_in_one_hop(session, service.current, org, surgery_id)  # an unknown surgery before the body
    settings = runtime.settings
    body = UploadBody(
        request, limit=settings.max_corrections_bytes, chunk_bytes=settings.upload_chunk_bytes, what="corrections"
    )
    body.check_declared_length()
    data = bytearray()
    async for chunk in body.chunks():
        data += chunk
    stored = await run_in_threadpool(
        service.put_file, session, runtime, org, surgery_id, fmt, bytes(data), mapping,
        source or f"{fmt} upload",
    )
    items = [CorrectionOut.of(row) for row in stored.corrections]
    return CorrectionsStored(
        stored=items,
        flagged=[item for item in items if item.flagged],
        retrain_job_id=stored.retrain_job.id if stored.retrain_job is not None else None,
    )


@router.get(
    "/corrections",
    summary="The surgery's corrections: the newest of each corrected frame",
    responses=surgery_problems(),
)
def list_corrections(surgery: CurrentSurgery, session: SessionDep, org: CurrentOrg) -> CorrectionList:
    return CorrectionList(items=[CorrectionOut.of(row) for row in service.current(session, org, surgery.id)])


@router.get(
    "/corrections/{frame}/mask.png",
    summary="A corrected frame's label map (PNG: 0 background, i + 1 the surgery's arm i)",
    responses={200: {"content": {"image/png": {}}}, **surgery_problems(CorrectionNotFound)},
    response_class=Response,
)
def get_correction_mask(
    frame: FramePath, surgery: CurrentSurgery, session: SessionDep, storage: StorageDep
) -> Response:
    row = service.newest_of_frame(session, surgery.id, frame)
    return stored_file(storage, row.labels_key, "image/png")


@router.delete(
    "/corrections/{frame}",
    status_code=status.HTTP_204_NO_CONTENT,
    summary="Remove one frame's correction (every version of it)",
    responses=surgery_problems(CorrectionNotFound),
)
def delete_correction(frame: FramePath, surgery: CurrentSurgery, session: SessionDep, storage: StorageDep) -> Response:
    service.delete_frame(session, storage, surgery.id, frame)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get(
    "/suggested-frames",
    summary="The frames whose correction would help most, with the reason",
    description=(
        "Read from the latest segmentation: frames where the network and the projection at T* disagree or the "
        "network is unsure, spread over the video; frames already corrected are left out."
    ),
    responses=surgery_problems(SuggestionsNeedSegmentation),
)
def get_suggested_frames(
    surgery: CurrentSurgery,
    session: SessionDep,
    count: Annotated[int, Query(ge=1, le=1000, description="How many frames to suggest.")] = 10,
) -> SuggestedFrames:
    segmentation_id, items = service.suggested_frames(session, surgery.id, count)
    return SuggestedFrames(segmentation_id=segmentation_id, items=[suggestion_out(item) for item in items])
