"""`/v1/surgeries/{id}/models`: the surgery's trained networks and their checkpoints."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Response

from ..deps import SessionDep, StorageDep
from ..routing import CommittingRoute
from ..stored_files import stored_file
from ..surgeries.deps import CurrentSurgery, path_result, surgery_problems
from .errors import ModelNotFound
from .models import TrainedModel
from .repository import ModelRepository
from .schemas import ModelList, ModelOut

router = APIRouter(route_class=CommittingRoute, prefix="/v1/surgeries/{surgery_id}/models", tags=["results"])

PathModel = Annotated[TrainedModel, path_result(ModelRepository, "model_id")]


@router.get("", summary="The surgery's trained models, newest first", responses=surgery_problems())
def list_models(surgery: CurrentSurgery, session: SessionDep) -> ModelList:
    return ModelList(items=[ModelOut.of(m) for m in ModelRepository(session).all(surgery.id)])


@router.get("/{model_id}", summary="One trained model", responses=surgery_problems(ModelNotFound))
def get_model(model: PathModel) -> ModelOut:
    return ModelOut.of(model)


@router.get(
    "/{model_id}/checkpoint",
    summary="Download the checkpoint (safetensors; `ssts segment --model` reads it)",
    responses=surgery_problems(ModelNotFound),
    response_class=Response,
)
def download_checkpoint(model: PathModel, storage: StorageDep) -> Response:
    return stored_file(
        storage, model.checkpoint_key, "application/octet-stream", download_name=f"model-v{model.version}.ckpt"
    )
