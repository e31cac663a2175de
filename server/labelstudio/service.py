"""Predictions for Label Studio tasks, read from stored masks: no model runs in a request.

A task's surgery is the connection's (`extra_params.surgery`, kept from `/setup`) or the task's
`data.surgery`; its frame is `data.frame` or the one its image names (`matching.frame_number`).
Its prediction is the export's own (`exports.service.labelstudio_prediction`) from the newest
segmentation of that surgery, through the same per-process encodings cache, so a batch costs a
few queries per surgery and no PNG decoding once the encodings are cached. Each arm's region
takes the project's Label for that arm (`BrushTarget.label_for`).

`/setup` answers the model version the backend will answer with (`ssts-segmentation-v{N}` of the
project's surgery), so Label Studio's "Retrieve predictions" skips tasks that already hold it.

A task this backend cannot answer (no surgery or frame to be told, a surgery that does not exist
or is another organisation's, no segmentation yet, a frame not segmented) gets an empty prediction
of the model family's name rather than an error: Label Studio drops the whole batch when a
backend fails, and asks again once a segmentation exists.
"""

from __future__ import annotations

import logging
import uuid
from collections.abc import Iterator, Sequence
from typing import Any

from sqlalchemy.orm import Session

from ..auth.models import Organisation
from ..exports import service as exports
from ..exports.errors import NoSegmentation
from ..exports.store import SegmentationEncodings
from ..storage import Storage
from ..surgeries.errors import SurgeryNotFound
from ..surgeries.service import get_surgery
from .matching import BrushTarget, ConnectionParams, brush_target, check_labels, connection_params, task_reference
from .models import LabelStudioProject
from .repository import LabelStudioProjectRepository

MODEL_CLASS = "SstsStoredMasks"
# The model version of an unanswered task, and of /setup before any surgery is known.
MODEL_FAMILY = "ssts-segmentation"
DEFAULT_TARGET = BrushTarget(exports.LS_FROM_NAME, exports.LS_TO_NAME, "image", ())

log = logging.getLogger("ssts.server.labelstudio")


def empty_prediction() -> dict[str, Any]:
    # No score: "no answer" is neither confident nor doubtful, and Label Studio sorts by score.
    return {"model_version": MODEL_FAMILY, "score": None, "result": []}


def setup(
    session: Session, organisation: Organisation, project: str | None, extra_params: Any, label_config: str | None
) -> str:
    """Keep the connection's `extra_params` for the project; the model version `/predict` will answer.

    Raises:
        ExtraParamsInvalid: `extra_params` cannot be used (see `matching.connection_params`).
        SurgeryNotFound: they name a surgery the organisation does not have.
    """
    params = connection_params(extra_params)
    arms: Sequence[str] = ()
    if params.surgery is not None:
        surgery = get_surgery(session, organisation, params.surgery)
        arms = [str(arm["name"]) for arm in surgery.description["robot"]["arms"]]
    check_labels(brush_target(label_config, DEFAULT_TARGET), params, arms)
    if project is None:
        return model_version(session, organisation, params.surgery)
    row = LabelStudioProjectRepository(session).get_or_add(organisation.id, project)
    row.params = params.to_json()
    row.surgery_id = params.surgery
    return model_version(session, organisation, row.surgery_id or row.seen_surgery_id)


def model_version(session: Session, organisation: Organisation, surgery_id: uuid.UUID | None) -> str:
    """`ssts-segmentation-v{N}` of the surgery's newest segmentation; the family name without one."""
    if surgery_id is None:
        return MODEL_FAMILY
    try:
        surgery = get_surgery(session, organisation, surgery_id)
        return exports.labelstudio_model_version(exports.latest_segmentation(session, surgery, None).version)
    except (SurgeryNotFound, NoSegmentation):
        return MODEL_FAMILY


def predict(
    session: Session,
    storage: Storage,
    organisation: Organisation,
    tasks: list[dict[str, Any]],
    label_config: str | None = None,
    project: str | None = None,
) -> Iterator[dict[str, Any]]:
    """One prediction per task, in order: from the stored masks, or empty (see the module's doc).

    Every query is made before this returns; the predictions are then built one at a time from
    the (cached) encodings as the iterator is read, so a large batch's answer can stream out in
    bounded memory after the request's session has closed. The regions name the project's
    BrushLabels tag, its image and its Labels (`label_config`), so a project whose config names
    them otherwise than the export's shows them too.
    """
    target = brush_target(label_config, DEFAULT_TARGET)
    row = LabelStudioProjectRepository(session).get(organisation.id, project) if project else None
    params = connection_params(row.params) if row is not None else ConnectionParams()
    surgeries: dict[uuid.UUID, SegmentationEncodings | None] = {}
    answers: list[tuple[SegmentationEncodings, int] | None] = []
    for task in tasks:
        ref = task_reference(task, target.image_key, params)
        enc = None
        if ref is not None:
            if ref[0] not in surgeries:
                surgeries[ref[0]] = newest_encodings(session, storage, organisation, ref[0])
            enc = surgeries[ref[0]]
        answers.append((enc, ref[1]) if ref is not None and enc is not None and ref[1] in enc.frames else None)
    unanswered = answers.count(None)
    if unanswered:
        log.info("labelstudio predict: %d of %d tasks without a stored mask got an empty prediction",
                 unanswered, len(tasks))
    _remember_surgery(session, organisation, project, row, [s for s, enc in surgeries.items() if enc is not None])
    return (
        _for_project(exports.labelstudio_prediction(*answer), target, params) if answer else empty_prediction()
        for answer in answers
    )


def _for_project(prediction: dict[str, Any], target: BrushTarget, params: ConnectionParams) -> dict[str, Any]:
    """The export's prediction with the project's tag names and Labels; arms without a Label are left out."""
    result = []
    for region in prediction["result"]:
        arm = region["value"]["brushlabels"][0]
        label = target.label_for(arm, params.labels) if target.labels else arm
        if label is None:
            continue
        result.append({
            **region, "from_name": target.from_name, "to_name": target.to_name,
            "value": {**region["value"], "brushlabels": [label]},
        })
    return {**prediction, "result": result}


def _remember_surgery(
    session: Session, organisation: Organisation, project: str | None, row: LabelStudioProject | None,
    answered: list[uuid.UUID],
) -> None:
    """Keep the surgery a project's tasks named (when they named one), for `/setup`'s model version."""
    if project is None or len(answered) != 1:
        return
    row = row or LabelStudioProjectRepository(session).get_or_add(organisation.id, project)
    if row.seen_surgery_id != answered[0]:
        row.seen_surgery_id = answered[0]


def newest_encodings(
    session: Session, storage: Storage, organisation: Organisation, surgery_id: uuid.UUID
) -> SegmentationEncodings | None:
    """The encodings of the surgery's newest segmentation; None when it has none or is not the organisation's."""
    try:
        surgery = get_surgery(session, organisation, surgery_id)
        segmentation = exports.latest_segmentation(session, surgery, None)
    except (SurgeryNotFound, NoSegmentation):
        return None
    return exports.encodings_of(session, storage, segmentation, surgery.upload("video"))
