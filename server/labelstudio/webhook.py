"""Label Studio's webhook: a submitted or updated annotation of a task we can match becomes that
frame's correction.

Label Studio creates a webhook at `<model url>/webhook` when a model is connected (every action,
with payload); a project's own webhook (Settings -> Webhooks) can point here too. Either sends
`{"action", "annotation", "task", "project"}`. The task is matched as `/predict` matches it
(`matching.task_reference`): the connection's `extra_params.surgery` or `data.surgery`, the
frame from `data.frame` or the image's name. Other actions, cancelled (skipped) annotations and
tasks that name no surgery of the organisation are acknowledged and left.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from sqlalchemy.orm import Session

from ..auth.models import Organisation
from ..corrections import service as corrections
from ..corrections.formats import decode_labelstudio_task
from ..corrections.schemas import CorrectionOut
from ..runtime import Runtime
from ..surgeries.errors import SurgeryNotFound
from ..surgeries.service import get_surgery
from .errors import WebhookPayloadMissing
from .matching import ConnectionParams, brush_target, connection_params, project_uid, task_reference
from .repository import LabelStudioProjectRepository
from .service import DEFAULT_TARGET

log = logging.getLogger("ssts.server.labelstudio")

ANNOTATION_ACTIONS = frozenset({"ANNOTATION_CREATED", "ANNOTATION_UPDATED"})


@dataclass(frozen=True)
class WebhookOutcome:
    """What the webhook did: `stored` (a correction), or `ignored` with the reason."""

    status: str
    reason: str | None = None
    correction: CorrectionOut | None = None

    def to_json(self) -> dict[str, Any]:
        doc: dict[str, Any] = {"status": self.status}
        if self.reason is not None:
            doc["reason"] = self.reason
        if self.correction is not None:
            doc["correction"] = self.correction.model_dump(mode="json")
        return doc


def handle(
    session: Session, runtime: Runtime, organisation: Organisation, payload: Mapping[str, Any]
) -> WebhookOutcome:
    """Store the annotation of an ANNOTATION_CREATED / ANNOTATION_UPDATED event as a correction.

    Raises:
        WebhookPayloadMissing: an annotation event without its annotation and task (the webhook's
            "send payload" is off).
        The corrections' format problems: an annotation of a matched task with unknown labels, a
            wrong size or a malformed mask (nothing is stored).
    """
    action = payload.get("action")
    if action not in ANNOTATION_ACTIONS:
        return WebhookOutcome("ignored", f"action {action!r} carries no annotation to store")
    annotation, task = payload.get("annotation"), payload.get("task")
    if not isinstance(annotation, dict) or not isinstance(task, dict):
        raise WebhookPayloadMissing(
            f"{action} without its annotation and task: in Label Studio, turn the webhook's 'Send payload' on "
            "(the webhook Label Studio creates for a connected model sends it)"
        )
    if annotation.get("was_cancelled"):
        return WebhookOutcome("ignored", "the annotation was skipped (cancelled)")
    sent_project = payload.get("project")
    project: Mapping[str, Any] = sent_project if isinstance(sent_project, dict) else {}
    project_id = project.get("id")
    params = _connection(session, organisation, project_uid(project))
    target_tag = brush_target(project.get("label_config"), DEFAULT_TARGET)
    ref = task_reference(task, target_tag.image_key, params)
    if ref is None:
        return _ignored(project_id, task, "the task names no surgery and frame (data.surgery and data.frame, the "
                        "connection's extra_params.surgery, or a frame number in the image's name)")
    surgery_id, frame = ref
    try:
        surgery = get_surgery(session, organisation, surgery_id, lock=True)
    except SurgeryNotFound:
        return _ignored(project_id, task, f"no surgery {surgery_id} in this organisation")
    # The connection maps arms to the project's labels; a correction maps them back.
    labels = {label: arm for arm, label in (params.labels or {}).items()}
    target = corrections.target_of(surgery, labels)
    # The frame as matched here (the connection's surgery and frame_base included), for the decoder.
    matched = {**task, "data": {**task["data"], "surgery": str(surgery.id), "frame": frame}}
    decoded = decode_labelstudio_task(matched, annotation, target)
    source = f"labelstudio webhook: project {project_id}, task {task.get('id')}, annotation {annotation.get('id')}"
    stored = corrections.store(session, runtime.storage, runtime.queue, surgery, [decoded], source,
                               runtime.settings.job_max_attempts)
    row = stored.corrections[0]
    log.info("labelstudio webhook: stored frame %d of surgery %s (version %d)", row.frame_index, surgery.id,
             row.version)
    return WebhookOutcome("stored", correction=CorrectionOut.of(row))


def _connection(session: Session, organisation: Organisation, project: str | None) -> ConnectionParams:
    row = LabelStudioProjectRepository(session).get(organisation.id, project) if project else None
    return connection_params(row.params) if row is not None else ConnectionParams()


def _ignored(project: Any, task: Mapping[str, Any], reason: str) -> WebhookOutcome:
    log.info("labelstudio webhook: task %s of project %s left: %s", task.get("id"), project, reason)
    return WebhookOutcome("ignored", reason)
