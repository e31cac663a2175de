"""Predictions for Label Studio tasks, read from stored masks: no model runs in a request.

A task made by the labelstudio export names its frame in `data.surgery` and `data.frame`.
Its prediction is the export's own (`exports.service.labelstudio_prediction`) from the
newest segmentation of that surgery, through the same per-process encodings cache, so a
batch costs a few queries per surgery and no PNG decoding once the encodings are cached.

A task this backend cannot answer (no such keys, a surgery that does not exist or is another
organisation's, no segmentation yet, a frame not segmented) gets an empty prediction rather
than an error: Label Studio drops the whole batch when a backend fails.
"""

from __future__ import annotations

import logging
import uuid
import xml.etree.ElementTree as ET
from typing import Any

from sqlalchemy.orm import Session

from ..auth.models import Organisation
from ..exports import service as exports
from ..exports.errors import NoSegmentation
from ..exports.store import SegmentationEncodings
from ..storage import Storage
from ..surgeries.errors import SurgeryNotFound
from ..surgeries.service import get_surgery

MODEL_CLASS = "SstsStoredMasks"
# The model version of /setup and of an empty prediction; a real one is `ssts-segmentation-v{n}`.
MODEL_FAMILY = "ssts-segmentation"

log = logging.getLogger("ssts.server.labelstudio")


def empty_prediction() -> dict[str, Any]:
    return {"model_version": MODEL_FAMILY, "score": 0.0, "result": []}


def task_frame(task: dict[str, Any]) -> tuple[uuid.UUID, int] | None:
    """The (surgery, 0-based frame) a task names in `data.surgery` and `data.frame`, or None."""
    data = task.get("data")
    if not isinstance(data, dict):
        return None
    surgery, frame = data.get("surgery"), data.get("frame")
    if isinstance(frame, str) and frame.isdigit():
        frame = int(frame)
    if not isinstance(surgery, str) or isinstance(frame, bool) or not isinstance(frame, int):
        return None
    try:
        return uuid.UUID(surgery), frame
    except ValueError:
        return None


def brush_names(label_config: str | None) -> tuple[str, str]:
    """(from_name, to_name) of the project's first BrushLabels tag; the export's when there is none."""
    default = (exports.LS_FROM_NAME, exports.LS_TO_NAME)
    if not label_config:
        return default
    try:
        root = ET.fromstring(label_config)  # expat does not fetch external entities
    except ET.ParseError:
        return default
    for tag in root.iter("BrushLabels"):
        name, to_name = tag.get("name"), tag.get("toName")
        if name and to_name:
            return name, to_name
    return default


def _renamed(prediction: dict[str, Any], names: tuple[str, str]) -> dict[str, Any]:
    if names == (exports.LS_FROM_NAME, exports.LS_TO_NAME):
        return prediction
    result = [{**region, "from_name": names[0], "to_name": names[1]} for region in prediction["result"]]
    return {**prediction, "result": result}


def predict(
    session: Session,
    storage: Storage,
    organisation: Organisation,
    tasks: list[dict[str, Any]],
    label_config: str | None = None,
) -> list[dict[str, Any]]:
    """One prediction per task, in order: from the stored masks, or empty (see the module's doc).

    The regions name the project's BrushLabels tag and its image (`label_config`), so a project
    whose config names them otherwise than the export's shows them too.
    """
    names = brush_names(label_config)
    surgeries: dict[uuid.UUID, SegmentationEncodings | None] = {}
    predictions = []
    unanswered = 0
    for task in tasks:
        ref = task_frame(task)
        enc = None
        if ref is not None:
            if ref[0] not in surgeries:
                surgeries[ref[0]] = newest_encodings(session, storage, organisation, ref[0])
            enc = surgeries[ref[0]]
        if ref is None or enc is None or ref[1] not in enc.frames:
            unanswered += 1
            predictions.append(empty_prediction())
            continue
        predictions.append(_renamed(exports.labelstudio_prediction(enc, ref[1]), names))
    if unanswered:
        log.info("labelstudio predict: %d of %d tasks without a stored mask got an empty prediction",
                 unanswered, len(tasks))
    return predictions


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
