"""Push a surgery's masks into a Label Studio project as predictions, through Label Studio's REST API.

What Label Studio's API does here (its docs, "Import tasks" and "Import pre-annotated data"):

- `GET /api/projects/{id}` answers the project, whose `label_config` is its labelling XML;
- `POST /api/projects/{id}/import` takes a JSON list of tasks; a task's `predictions` are
  imported with it as pre-annotations. The Community edition answers `201` with
  `task_count`, `annotation_count` and `prediction_count`; editions that import in the
  background answer `{"import": ID}`, to poll at `GET /api/projects/{id}/imports/{ID}` until
  its `status` is `completed` (or `failed`, with `error`);
- every call carries `Authorization: Token <key>` (the legacy API token of the user's
  Account & Settings page).

Our `labelstudio` export is such a list already (docs/api.md): one task per frame, its
`data.image` the frame's URL on the SSTS server and one prediction of `brushlabels` regions
`from_name: "tool"`, `to_name: "image"`, labelled with the arms' names (`left`, `right`; `tool`
for a segmentation saved before arms were told apart). So the project's config must have
`<Image name="image" value="$image"/>` and `<BrushLabels name="tool" toName="image">` holding
a `<Label>` for each label the predictions use; `push` checks that first, since Label Studio
would import the tasks and show no masks.
"""

from __future__ import annotations

import time
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any
from xml.sax.saxutils import escape

import httpx

from .client import Client
from .errors import ClientError
from .exports import Frames

FROM_NAME = "tool"
TO_NAME = "image"
DATA_KEY = "image"
# Label Studio refuses a POST over 250k tasks or 200 MB; a frame's brush RLE is a few tens of kB.
BATCH_TASKS = 500

_COLOURS = ("#ff0000", "#0000ff", "#00c000", "#ff9900", "#cc00cc", "#00cccc")


def label_config(labels: Sequence[str] = ("tool",)) -> str:
    """A labelling config that shows our predictions: one brush Label per label (arm)."""
    items = "\n".join(
        f'    <Label value="{escape(label, {chr(34): "&quot;"})}" background="{_COLOURS[i % len(_COLOURS)]}"/>'
        for i, label in enumerate(labels)
    )
    return (
        f'<View>\n  <Image name="{TO_NAME}" value="${DATA_KEY}" zoom="true"/>\n'
        f'  <BrushLabels name="{FROM_NAME}" toName="{TO_NAME}">\n{items}\n  </BrushLabels>\n</View>'
    )


LABEL_CONFIG = label_config()


class LabelStudioError(ClientError):
    """Label Studio refused a call, could not be reached, or the project cannot show our masks."""

    def __init__(self, message: str, *, status: int | None = None, body: Any = None) -> None:
        super().__init__(" ".join(message.split()))
        self.status = status
        self.body = body


@dataclass(frozen=True)
class ImportResult:
    """What Label Studio reported of an import (summed over its batches)."""

    project: int
    task_count: int
    prediction_count: int | None
    annotation_count: int | None
    responses: list[dict[str, Any]] = field(repr=False, compare=False)

    def to_json(self) -> dict[str, Any]:
        return {
            "project": self.project,
            "task_count": self.task_count,
            "prediction_count": self.prediction_count,
            "annotation_count": self.annotation_count,
            "responses": self.responses,
        }


class LabelStudio:
    """The few calls of Label Studio's REST API that a push needs."""

    def __init__(
        self,
        url: str,
        token: str,
        *,
        timeout: float = 60.0,
        http_client: httpx.Client | None = None,
    ) -> None:
        self.url = url.rstrip("/")
        self._owns_client = http_client is None
        self._http = http_client or httpx.Client(timeout=timeout)
        self._headers = {"Authorization": f"Token {token}"}

    def close(self) -> None:
        if self._owns_client:
            self._http.close()

    def __enter__(self) -> LabelStudio:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def project(self, project: int) -> dict[str, Any]:
        doc: dict[str, Any] = self._call("GET", f"/api/projects/{project}")
        return doc

    def import_tasks(
        self, project: int, tasks: Sequence[dict[str, Any]], *, poll_s: float = 1.0, timeout: float = 600.0
    ) -> dict[str, Any]:
        """Import one batch of tasks; a background import is followed until it ends."""
        doc: dict[str, Any] = self._call("POST", f"/api/projects/{project}/import", json=list(tasks))
        if "import" not in doc or "task_count" in doc:
            return doc
        import_id = doc["import"]
        deadline = time.monotonic() + timeout
        while True:
            state: dict[str, Any] = self._call("GET", f"/api/projects/{project}/imports/{import_id}")
            status = state.get("status")
            if status == "completed":
                return state
            if status == "failed":
                raise LabelStudioError(
                    f"Label Studio's import {import_id} into project {project} failed: {state.get('error') or state}",
                    body=state,
                )
            if time.monotonic() > deadline:
                raise LabelStudioError(f"Label Studio's import {import_id} is still {status} after {timeout:g} s")
            time.sleep(poll_s)

    def _call(self, method: str, path: str, *, json: Any = None) -> Any:
        url = self.url + path
        try:
            response = self._http.request(method, url, json=json, headers=self._headers)
        except httpx.TransportError as exc:
            raise LabelStudioError(f"cannot reach Label Studio at {url} ({exc or type(exc).__name__})") from exc
        if response.is_error:
            raise LabelStudioError(
                f"Label Studio answered {response.status_code} to {method} {url}: {_error_text(response)}",
                status=response.status_code,
                body=response.text,
            )
        try:
            return response.json()
        except ValueError as exc:
            raise LabelStudioError(
                f"Label Studio's answer to {method} {url} is not JSON; is {self.url} Label Studio?"
            ) from exc


def push(
    client: Client,
    surgery_id: str,
    *,
    ls_url: str,
    ls_token: str,
    project: int,
    frames: Frames = None,
    segmentation_id: str | None = None,
    links: str | None = None,
    check_config: bool = True,
    batch_tasks: int = BATCH_TASKS,
    http_client: httpx.Client | None = None,
) -> ImportResult:
    """Import the surgery's masks (the newest segmentation, or `segmentation_id`) into Label
    Studio project `project` as tasks with predictions.

    The tasks' images are frame URLs on the SSTS server (`client.base_url`), signed links by
    default, which Label Studio fetches without a token until they expire; `links="plain"`
    gives bare URLs, which need the token (a proxy that adds it).

    Raises:
        LabelStudioError: Label Studio refused or cannot be reached, or (with `check_config`)
            the project's labelling config has no BrushLabels `tool` on Image `image`.
        ApiError: the SSTS server refused the export (no segmentation, bad frames, ...).
    """
    with LabelStudio(ls_url, ls_token, http_client=http_client) as ls:
        # The project first: a wrong URL, key or project fails before the export is fetched.
        config = str(ls.project(project).get("label_config") or "") if check_config else None
        tasks = client.masks.labelstudio_tasks(surgery_id, frames, segmentation_id, links)
        if config is not None:
            check_label_config(config, used_labels(tasks), project=project)
        responses = [ls.import_tasks(project, tasks[i : i + batch_tasks]) for i in range(0, len(tasks), batch_tasks)]
    return ImportResult(
        project=project,
        task_count=sum(int(r.get("task_count") or 0) for r in responses),
        prediction_count=_sum(r.get("prediction_count", r.get("predictions_count")) for r in responses),
        annotation_count=_sum(r.get("annotation_count") for r in responses),
        responses=responses,
    )


def used_labels(tasks: Iterable[dict[str, Any]]) -> list[str]:
    """The brush labels the tasks' predictions use, in order of first use."""
    labels: dict[str, None] = {}
    for task in tasks:
        for prediction in task.get("predictions") or []:
            for region in prediction.get("result") or []:
                labels.update(dict.fromkeys(region.get("value", {}).get("brushlabels") or []))
    return list(labels)


def check_label_config(config: str, labels: Sequence[str] = ("tool",), *, project: int | None = None) -> None:
    """Refuse a labelling config that would not show our predictions.

    Raises:
        LabelStudioError: no `<Image name="image" value="$image">`, no `<BrushLabels name="tool"
            toName="image">`, or a label the predictions use missing from the BrushLabels.
    """
    which = f"project {project}'s labelling config" if project is not None else "the labelling config"
    hint = f"; use a config such as {' '.join(label_config(labels or ('tool',)).split())}"
    try:
        root = ET.fromstring(config)
    except ET.ParseError as exc:
        raise LabelStudioError(f"{which} is not XML ({exc}){hint}") from exc
    tags = [(el.tag.lower(), el) for el in root.iter()]
    images = [el for tag, el in tags if tag == "image" and el.get("name") == TO_NAME]
    if not images:
        raise LabelStudioError(f'{which} has no <Image name="{TO_NAME}" value="${DATA_KEY}">{hint}')
    if images[0].get("value") != f"${DATA_KEY}":
        raise LabelStudioError(
            f'{which}: <Image name="{TO_NAME}"> reads {images[0].get("value")!r}, but our tasks put the '
            f'frame\'s URL in "{DATA_KEY}": set value="${DATA_KEY}"'
        )
    brushes = [el for tag, el in tags if tag == "brushlabels" and el.get("name") == FROM_NAME]
    if not brushes:
        raise LabelStudioError(f'{which} has no <BrushLabels name="{FROM_NAME}" toName="{TO_NAME}">{hint}')
    targets = [t.strip() for t in (brushes[0].get("toName") or "").split(",")]
    if TO_NAME not in targets:
        raise LabelStudioError(
            f'{which}: <BrushLabels name="{FROM_NAME}"> is bound to {brushes[0].get("toName")!r}, '
            f'not to the image "{TO_NAME}": set toName="{TO_NAME}"'
        )
    have = {el.get("value") for el in brushes[0].iter() if el.tag.lower() == "label"}
    missing = [label for label in labels if label not in have]
    if missing:
        raise LabelStudioError(
            f'{which}: <BrushLabels name="{FROM_NAME}"> has no <Label> for {", ".join(map(repr, missing))}, '
            f'which the masks use: add <Label value="..."/> for each'
        )


def _sum(values: Iterable[Any]) -> int | None:
    numbers = [int(v) for v in values if v is not None]
    return sum(numbers) if numbers else None


def _error_text(response: httpx.Response) -> str:
    """Label Studio's error, in one line: DRF's `detail`, and its `validation_errors` when given."""
    try:
        doc = response.json()
    except ValueError:
        return " ".join(response.text.split())[:300] or response.reason_phrase
    if isinstance(doc, dict):
        parts = [str(doc["detail"])] if doc.get("detail") else []
        errors = doc.get("validation_errors")
        if errors:
            parts.append(str(errors))
        return "; ".join(parts) or str(doc)[:300]
    return str(doc)[:300]
