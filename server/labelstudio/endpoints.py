"""The Label Studio ML backend: `/labelstudio/health`, `/setup`, `/predict`, `/webhook`.

Label Studio's model connection (project Settings -> Model) points at `http://HOST:8000/labelstudio`
and sends HTTP Basic credentials: any user name, an API token as password. Every route needs
them. Label Studio's timeouts are short (health 1 s, setup 3 s, predict 100 s): each route reads
the database and the encodings cache only.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator
from typing import Annotated, Any

from fastapi import APIRouter, Body
from fastapi.responses import StreamingResponse

from ..auth.deps import LabelStudioOrg
from ..auth.errors import BasicTokenInvalid, BasicTokenMissing
from ..corrections.errors import FORMAT_PROBLEMS
from ..deps import RuntimeDep, SessionDep, SettingsDep, StorageDep
from ..errors import InvalidRequest, PayloadTooLarge, ProblemError, RequestBodyTimeout, problem_responses
from ..routing import CommittingRoute
from ..surgeries.errors import SurgeryNotFound
from . import service
from . import webhook as labelstudio_webhook
from .errors import ExtraParamsInvalid, TooManyTasks, WebhookPayloadMissing
from .schemas import HealthResponse, PredictRequest, PredictResponse, SetupRequest, SetupResponse

router = APIRouter(route_class=CommittingRoute, prefix="/labelstudio", tags=["labelstudio"])
log = logging.getLogger("ssts.server.labelstudio")

_ERRORS = problem_responses(BasicTokenMissing, BasicTokenInvalid, InvalidRequest)
# Routes with a body: FastAPI's body limit and the slow-body timeout can answer too.
_BODY_ERRORS = (PayloadTooLarge, RequestBodyTimeout)


@router.get("/health", summary="Label Studio's health check", responses=_ERRORS)
def health(_: LabelStudioOrg) -> HealthResponse:
    return HealthResponse(status="UP", model_class=service.MODEL_CLASS)


@router.post(
    "/setup",
    summary="Label Studio's connection of a project: its extra_params kept, the model version answered",
    description=(
        "Label Studio calls it when a model is connected and before every batch of predictions. The answer is "
        "the version `/predict` gives the project's tasks, so that Label Studio skips tasks already holding it."
    ),
    responses=problem_responses(BasicTokenMissing, BasicTokenInvalid, InvalidRequest, ExtraParamsInvalid,
                                SurgeryNotFound, *_BODY_ERRORS),
)
def setup(body: SetupRequest, org: LabelStudioOrg, session: SessionDep) -> SetupResponse:
    project = str(body.project) if body.project is not None else None
    try:
        version = service.setup(session, org, project, body.extra_params, body.label_schema)
    except ProblemError as exc:
        # Label Studio shows a refused connection's status line only: the reason goes to the log too.
        log.warning("labelstudio setup of project %s refused: %s", project, exc.detail)
        raise
    return SetupResponse(model_version=version)


@router.post(
    "/predict",
    summary="Predictions of tasks from a labelstudio export, from the stored masks",
    description=(
        "One prediction per task, in order. A task's surgery is the connection's `extra_params.surgery` or its "
        "`data.surgery`; its frame `data.frame` or the one its image's file name gives. A task the token's "
        "organisation has no stored mask for gets an empty prediction (`result: []`), not an error."
    ),
    response_model=PredictResponse,
    responses=problem_responses(BasicTokenMissing, BasicTokenInvalid, InvalidRequest, TooManyTasks, *_BODY_ERRORS),
)
def predict(
    body: PredictRequest, org: LabelStudioOrg, session: SessionDep, storage: StorageDep, settings: SettingsDep
) -> StreamingResponse:
    limit = settings.labelstudio_max_tasks
    if len(body.tasks) > limit:
        raise TooManyTasks(
            f"{len(body.tasks)} tasks in one request; this server answers at most {limit} "
            "(SSTS_LABELSTUDIO_MAX_TASKS): select fewer tasks in Label Studio's Data Manager before "
            "\"Retrieve predictions\", or push the predictions with `ssts-client labelstudio push`",
            limit=limit,
        )
    project = str(body.project) if body.project is not None else None
    predictions = service.predict(session, storage, org, body.tasks, body.label_config, project)
    # Streamed a prediction at a time (each tens of kB of RLE): memory stays that of one, whatever the batch.
    return StreamingResponse(_results_json(predictions), media_type="application/json")


def _results_json(predictions: Iterator[dict[str, Any]]) -> Iterator[bytes]:
    yield b'{"results":['
    for k, prediction in enumerate(predictions):
        yield (b"," if k else b"") + json.dumps(prediction, separators=(",", ":")).encode()
    yield b"]}"


@router.post(
    "/webhook",
    summary="Label Studio's events: a submitted or updated annotation becomes its frame's correction",
    description=(
        "ANNOTATION_CREATED and ANNOTATION_UPDATED with their payload store the annotation of a task matched as "
        "`/predict` matches it, as that frame's next correction (it may queue a retrain: the surgery's "
        "auto_retrain_after). Other actions, skipped annotations and tasks of no surgery of the organisation are "
        "acknowledged (`status: ignored`, with the reason). Set up: docs/api.md, 'Corrections from Label Studio'."
    ),
    responses=problem_responses(BasicTokenMissing, BasicTokenInvalid, InvalidRequest, WebhookPayloadMissing,
                                *FORMAT_PROBLEMS, *_BODY_ERRORS),
)
def webhook(
    payload: Annotated[
        dict[str, Any], Body(description="Label Studio's webhook body: action, annotation, task, project.")
    ],
    org: LabelStudioOrg, session: SessionDep, runtime: RuntimeDep,
) -> dict[str, Any]:
    try:
        return labelstudio_webhook.handle(session, runtime, org, payload).to_json()
    except ProblemError as exc:
        # Label Studio does not show a webhook's answer: the reason goes to the log too.
        log.warning("labelstudio webhook refused: %s", exc.detail)
        raise
