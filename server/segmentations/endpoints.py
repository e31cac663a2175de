"""`/v1/surgeries/{id}/segmentations`: the masks segment jobs produced (exports: server/exports/)."""

from __future__ import annotations

import uuid
from typing import Any

from fastapi import APIRouter, Response

from ..auth.deps import CurrentOrg
from ..auth.errors import TokenInvalid, TokenMissing
from ..deps import SessionDep, StorageDep
from ..errors import InvalidRequest, ProblemError, problem_responses
from ..jobs.errors import FrameNotFound
from ..surgeries.errors import SurgeryNotFound
from ..surgeries.service import get_surgery
from .errors import SegmentationNotFound
from .repository import SegmentationRepository
from .schemas import SegmentationList, SegmentationOut

router = APIRouter(prefix="/v1/surgeries/{surgery_id}/segmentations", tags=["results"])


def _errors(*errors: type[ProblemError]) -> dict[int | str, dict[str, Any]]:
    return problem_responses(TokenMissing, TokenInvalid, InvalidRequest, SurgeryNotFound, *errors)


@router.get("", summary="The surgery's segmentations, newest first", responses=_errors())
def list_segmentations(surgery_id: uuid.UUID, org: CurrentOrg, session: SessionDep) -> SegmentationList:
    surgery = get_surgery(session, org, surgery_id)
    return SegmentationList(items=[SegmentationOut.of(s) for s in SegmentationRepository(session).all(surgery.id)])


@router.get(
    "/{segmentation_id}/masks/{frame}.png",
    summary="The stored mask of one frame (0-based): arm labels 0, 1, 2, ... (encoding arms) or 0/255 (binary)",
    responses=_errors(SegmentationNotFound, FrameNotFound),
    response_class=Response,
)
def get_mask(
    surgery_id: uuid.UUID,
    segmentation_id: uuid.UUID,
    frame: int,
    org: CurrentOrg,
    session: SessionDep,
    storage: StorageDep,
) -> Response:
    surgery = get_surgery(session, org, surgery_id)
    segmentation = SegmentationRepository(session).require(surgery.id, segmentation_id)
    mask = next((m for m in segmentation.masks if m.frame_index == frame), None)
    if mask is None:
        raise FrameNotFound(f"segmentation {segmentation_id} has no mask for frame {frame}")
    return Response(storage.read_bytes(mask.storage_key), media_type="image/png")
