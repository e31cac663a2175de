"""`/v1/surgeries/{id}/models`: the surgery's trained networks and their checkpoints."""

from __future__ import annotations

import uuid
from typing import Any

from fastapi import APIRouter, Response

from ..auth.deps import CurrentOrg
from ..auth.errors import TokenInvalid, TokenMissing
from ..deps import SessionDep, StorageDep
from ..errors import InvalidRequest, ProblemError, problem_responses
from ..surgeries.errors import SurgeryNotFound
from ..surgeries.service import get_surgery
from .errors import ModelNotFound
from .repository import ModelRepository
from .schemas import ModelList, ModelOut

router = APIRouter(prefix="/v1/surgeries/{surgery_id}/models", tags=["results"])


def _errors(*errors: type[ProblemError]) -> dict[int | str, dict[str, Any]]:
    return problem_responses(TokenMissing, TokenInvalid, InvalidRequest, SurgeryNotFound, *errors)


@router.get("", summary="The surgery's trained models, newest first", responses=_errors())
def list_models(surgery_id: uuid.UUID, org: CurrentOrg, session: SessionDep) -> ModelList:
    surgery = get_surgery(session, org, surgery_id)
    return ModelList(items=[ModelOut.of(m) for m in ModelRepository(session).all(surgery.id)])


@router.get("/{model_id}", summary="One trained model", responses=_errors(ModelNotFound))
def get_model(surgery_id: uuid.UUID, model_id: uuid.UUID, org: CurrentOrg, session: SessionDep) -> ModelOut:
    surgery = get_surgery(session, org, surgery_id)
    model = ModelRepository(session).require(surgery.id, model_id)
    return ModelOut.of(model)


@router.get(
    "/{model_id}/checkpoint",
    summary="Download the checkpoint (safetensors; `ssts segment --model` reads it)",
    responses=_errors(ModelNotFound),
    response_class=Response,
)
def download_checkpoint(
    surgery_id: uuid.UUID, model_id: uuid.UUID, org: CurrentOrg, session: SessionDep, storage: StorageDep
) -> Response:
    surgery = get_surgery(session, org, surgery_id)
    model = ModelRepository(session).require(surgery.id, model_id)
    return Response(
        storage.read_bytes(model.checkpoint_key),
        media_type="application/octet-stream",
        headers={"Content-Disposition": f'attachment; filename="model-v{model.version}.ckpt"'},
    )
