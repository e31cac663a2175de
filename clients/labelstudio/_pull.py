"""`pull`: the annotations of a Label Studio project, sent to the SSTS server as a surgery's
corrections (docs/client.md, "Corrections back from Label Studio and CVAT")."""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import httpx

from ..client import Client
from ..corrections import SOURCE_CHARS, Labels
from ..models import CorrectionsStored
from ._api import LabelStudio
from ._errors import LabelStudioError


@dataclass(frozen=True)
class PullResult:
    """What a pull read from the project and what the server stored of it."""

    project: int
    tasks: int  # tasks with an annotation, as Label Studio exported them
    sent: int  # of those, the ones sent: the surgery's, and those that name no surgery
    skipped: int  # of those, the ones of other surgeries (their `data.surgery`)
    corrections: CorrectionsStored | None  # None when there was nothing to send

    def to_json(self) -> dict[str, Any]:
        answer = self.corrections.raw if self.corrections is not None else {"stored": [], "flagged": []}
        return {"project": self.project, "tasks": self.tasks, "sent": self.sent, "skipped": self.skipped, **answer}


def pull(
    client: Client,
    surgery_id: str,
    *,
    ls_url: str,
    ls_token: str,
    project: int,
    labels: Labels | None = None,
    source: str | None = None,
    http_client: httpx.Client | None = None,
) -> PullResult:
    """Send the annotations of Label Studio project `project` to surgery `surgery_id` as
    corrections (`format=labelstudio`): Label Studio's JSON export of its annotated tasks.

    A task of our export names its surgery (`data.surgery`): the tasks of other surgeries stay
    out, so one project may hold several surgeries. A task that names none (a team's own
    images) is sent, and the server finds its frame from its image; `labels` maps the
    project's brush labels to the arms where they are not the arms' names. The server stores
    every task's newest annotation, or refuses them all and says why (ApiError).

    Args:
        source: kept with the corrections; default `labelstudio {ls_url}/projects/{project}`.

    Raises:
        LabelStudioError: Label Studio refused or cannot be reached, the project is missing, or
            every annotated task is of another surgery.
        ApiError: the server refused the annotations (no frame matched, unknown labels, ...).
    """
    with LabelStudio(ls_url, ls_token, http_client=http_client) as ls:
        tasks = ls.export_tasks(project)
        where = f"labelstudio {ls.url}/projects/{project}"
    if not tasks:
        return PullResult(project, 0, 0, 0, None)
    ours = [task for task in tasks if _surgery(task) in (None, surgery_id.lower())]
    if not ours:
        raise LabelStudioError(
            f"Label Studio project {project}'s {len(tasks)} annotated tasks are all of other surgeries "
            f"({', '.join(sorted(_surgeries(tasks)))}), none of surgery {surgery_id}: pull with the surgery they show"
        )
    body = json.dumps(ours, separators=(",", ":")).encode()
    stored = client.corrections.put(
        surgery_id, body, "labelstudio", labels=labels, source=source or where[:SOURCE_CHARS]
    )
    return PullResult(project, len(tasks), len(ours), len(tasks) - len(ours), stored)


def _surgery(task: dict[str, Any]) -> str | None:
    surgery = (task.get("data") or {}).get("surgery")
    return None if surgery is None else str(surgery).lower()


def _surgeries(tasks: Iterable[dict[str, Any]]) -> set[str]:
    return {s for s in map(_surgery, tasks) if s is not None}
