"""`/v1/surgeries/{id}/segmentations`: the masks segment jobs produced (exports: server/exports/)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Response

from ..deps import SessionDep, StorageDep
from ..jobs.errors import FrameNotFound
from ..routing import CommittingRoute
from ..stored_files import frame_png
from ..surgeries.deps import CurrentSurgery, path_result, surgery_problems
from .errors import SegmentationNotFound
from .models import Segmentation
from .repository import SegmentationRepository
from .schemas import SegmentationList, SegmentationOut

router = APIRouter(route_class=CommittingRoute, prefix="/v1/surgeries/{surgery_id}/segmentations", tags=["results"])

PathSegmentation = Annotated[Segmentation, path_result(SegmentationRepository, "segmentation_id")]


@router.get("", summary="The surgery's segmentations, newest first", responses=surgery_problems())
def list_segmentations(surgery: CurrentSurgery, session: SessionDep) -> SegmentationList:
    return SegmentationList(items=[SegmentationOut.of(s) for s in SegmentationRepository(session).all(surgery.id)])


@router.get(
    "/{segmentation_id}/masks/{frame}.png",
    summary="The stored mask of one frame (0-based): arm labels 0, 1, 2, ... (encoding arms) or 0/255 (binary)",
    responses=surgery_problems(SegmentationNotFound, FrameNotFound),
    response_class=Response,
)
def get_mask(segmentation: PathSegmentation, frame: int, storage: StorageDep) -> Response:
    return frame_png(
        storage, segmentation.masks, frame, missing=f"segmentation {segmentation.id} has no mask for frame {frame}"
    )
