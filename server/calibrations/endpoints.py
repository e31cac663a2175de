"""`/v1/surgeries/{id}/calibration`: T* of the surgery, its versions, traces, label masks and contact sheets."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Response

from ..deps import SessionDep, StorageDep
from ..jobs.errors import FrameNotFound
from ..routing import CommittingRoute
from ..stored_files import frame_png, stored_file
from ..surgeries.deps import CurrentSurgery, path_result, surgery_problems
from .errors import CalibrationNotFound, OverviewMissing
from .models import Calibration
from .repository import CalibrationRepository
from .schemas import CalibrationList, CalibrationOut

router = APIRouter(route_class=CommittingRoute, prefix="/v1/surgeries/{surgery_id}", tags=["results"])

PathCalibration = Annotated[Calibration, path_result(CalibrationRepository, "calibration_id")]


@router.get("/calibration", summary="The latest calibration (T*) and every version", responses=surgery_problems())
def get_calibrations(surgery: CurrentSurgery, session: SessionDep) -> CalibrationList:
    items = [CalibrationOut.of(c) for c in CalibrationRepository(session).all(surgery.id)]
    return CalibrationList(latest=items[0] if items else None, items=items)


@router.get(
    "/calibrations/{calibration_id}/trace",
    summary="The calibration's search trace (JSON, as the CLI's calibration.json)",
    responses=surgery_problems(CalibrationNotFound),
    response_class=Response,
)
def get_trace(calibration: PathCalibration, storage: StorageDep) -> Response:
    if calibration.trace_key is None:
        raise CalibrationNotFound(f"surgery {calibration.surgery_id} has no calibration {calibration.id}")
    return stored_file(storage, calibration.trace_key, "application/json")


@router.get(
    "/calibrations/{calibration_id}/labels/{frame}.png",
    summary="The 0/255 label mask the calibration drew for one frame (0-based)",
    responses=surgery_problems(CalibrationNotFound, FrameNotFound),
    response_class=Response,
)
def get_label(calibration: PathCalibration, frame: int, storage: StorageDep) -> Response:
    return frame_png(
        storage, calibration.labels, frame,
        missing=f"calibration {calibration.id} drew no label for frame {frame}; its frames are {calibration.frames}",
    )


@router.get(
    "/calibrations/{calibration_id}/overview.png",
    summary="The calibration's contact sheet: its frames with the outlines at the guess and at T*, and the verdict",
    responses={200: {"content": {"image/png": {}}}, **surgery_problems(CalibrationNotFound, OverviewMissing)},
    response_class=Response,
)
def get_overview(calibration: PathCalibration, storage: StorageDep) -> Response:
    if calibration.overview_key is None:
        raise OverviewMissing(
            f"calibration {calibration.id} was saved before contact sheets were kept: run a calibrate job "
            f"(POST /v1/surgeries/{calibration.surgery_id}/jobs with kind 'calibrate') for one with its contact sheet"
        )
    return stored_file(storage, calibration.overview_key, "image/png")
