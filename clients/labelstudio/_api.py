"""The calls of Label Studio's REST API that a push makes, as Label Studio 1.23 answers them.

- `GET /api/projects/{id}`: the project; its `label_config` is the labelling XML.
- `POST /api/projects/{id}/import`: a JSON list of tasks, each with its `predictions`. The
  Community edition answers 201 with `task_count`, `annotation_count`, `prediction_count`;
  editions that import in the background answer `{"import": ID}`, polled at
  `GET /api/projects/{id}/imports/{ID}` until `completed` (or `failed`, with `error`).
- `GET /api/tasks/?project=ID&page=N&page_size=M&query=...`: the data manager's task list,
  `{"total", "tasks": [...]}`; `query` holds its filters (here `data.surgery` equal to the
  surgery), `include` the fields wanted, and `fields=all` makes it fill
  `predictions_model_versions` (the task's predictions' versions, comma-joined).
- `PATCH /api/tasks/{id}` `{"data": ...}`: a task's data, replaced (one task a call: Label Studio
  has no bulk update).
- `POST /api/dm/actions?id=delete_tasks_predictions&project=ID` with
  `{"selectedItems": {"all": false, "included": [task ids]}}`: every prediction of those tasks.
- `GET /api/predictions?task=ID` and `DELETE /api/predictions/{id}`: one task's predictions.
- `POST /api/projects/{id}/import/predictions`: `[{"task": ID, "result", "score",
  "model_version"}, ...]`, answered `{"created": N}`.

And the one call of a pull:

- `GET /api/projects/{id}/export?exportType=JSON`: Label Studio's JSON export, a list of the
  tasks that have an annotation (`download_all_tasks=false`), each with `id`, `data`,
  `annotations` (`result`, `was_cancelled`, `completed_by`, ...), `predictions` and `drafts`;
  `download_resources=false` keeps Label Studio from fetching the tasks' images meanwhile.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from typing import Any

import httpx

from ._auth import LabelStudioAuth, TokenKind
from ._errors import LabelStudioError, error_text

# Fields of a listed task that a push reads (the data manager's `include`).
_TASK_FIELDS = "id,data,total_predictions,predictions_model_versions"


class LabelStudio:
    """A Label Studio server, called with a Personal Access Token or a legacy token (told apart
    by their form: see `token_kind`). Safe to share between threads."""

    def __init__(self, url: str, token: str, *, timeout: float = 60.0, http_client: httpx.Client | None = None) -> None:
        self.url = url.rstrip("/")
        self._owns_client = http_client is None
        self._http = http_client or httpx.Client(timeout=timeout, limits=httpx.Limits(max_connections=16))
        self._auth = LabelStudioAuth(self.url, token)

    @property
    def token_kind(self) -> TokenKind:
        return self._auth.kind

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

    def create_project(self, title: str, label_config: str) -> dict[str, Any]:
        """A new project (`POST /api/projects`) with this labelling config; Label Studio's answer, `id` included."""
        doc: dict[str, Any] = self._call("POST", "/api/projects", json={"title": title, "label_config": label_config})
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

    def surgery_tasks(self, project: int, surgery_id: str, *, page_size: int = 1000) -> list[dict[str, Any]]:
        """The project's tasks whose `data.surgery` is `surgery_id`, by id: `id`, `data`,
        `total_predictions` and `predictions_model_versions`."""
        query = {
            "filters": {
                "conjunction": "and",
                "items": [
                    {"filter": "filter:tasks:data.surgery", "operator": "equal", "type": "String", "value": surgery_id}
                ],
            },
            "ordering": ["tasks:id"],  # pages of one stable order
        }
        params = {
            "project": project,
            "page_size": page_size,
            "query": json.dumps(query),
            "include": _TASK_FIELDS,
            "fields": "all",
            "resolve_uri": "false",
        }
        tasks: list[dict[str, Any]] = []
        page = 1
        while True:
            doc = self._call("GET", "/api/tasks/", params={**params, "page": page})
            tasks.extend(doc["tasks"])
            if not doc["tasks"] or len(tasks) >= int(doc["total"]):
                break
            page += 1
        # The filter is Label Studio's; the surgery is checked here too, since a task is changed on it.
        return [t for t in tasks if (t.get("data") or {}).get("surgery") == surgery_id]

    def update_task_data(self, task_id: int, data: dict[str, Any]) -> None:
        self._call("PATCH", f"/api/tasks/{task_id}", json={"data": data})

    def delete_task_predictions(self, project: int, task_ids: Sequence[int]) -> int:
        """Delete every prediction of the tasks; the number deleted."""
        doc = self._call(
            "POST",
            "/api/dm/actions",
            params={"id": "delete_tasks_predictions", "project": project},
            json={"selectedItems": {"all": False, "included": list(task_ids)}},
        )
        return int(doc.get("processed_items") or 0)

    def predictions(self, task_id: int) -> list[dict[str, Any]]:
        found: list[dict[str, Any]] = self._call("GET", "/api/predictions", params={"task": task_id})
        return found

    def delete_prediction(self, prediction_id: int) -> None:
        self._call("DELETE", f"/api/predictions/{prediction_id}")

    def import_predictions(self, project: int, predictions: Sequence[dict[str, Any]]) -> int:
        """Add predictions (`{"task": ID, "result", "score", "model_version"}`) to existing tasks."""
        doc = self._call("POST", f"/api/projects/{project}/import/predictions", json=list(predictions))
        return int(doc.get("created") or 0)

    def export_tasks(self, project: int) -> list[dict[str, Any]]:
        """The project's tasks that have an annotation, as Label Studio's JSON export holds them."""
        params = {"exportType": "JSON", "download_all_tasks": "false", "download_resources": "false"}
        doc = self._call("GET", f"/api/projects/{project}/export", params=params)
        if not isinstance(doc, list):
            raise LabelStudioError(
                f"Label Studio's JSON export of project {project} is not a list of tasks; is {self.url} Label Studio?"
            )
        return doc

    def _call(self, method: str, path: str, *, json: Any = None, params: dict[str, Any] | None = None) -> Any:
        url = self.url + path
        try:
            response = self._http.request(method, url, json=json, params=params, auth=self._auth)
        except httpx.ConnectError as exc:
            raise LabelStudioError(f"cannot reach Label Studio at {url} ({exc or type(exc).__name__})") from exc
        except httpx.TransportError as exc:
            raise LabelStudioError(
                f"the connection to Label Studio at {url} failed ({exc or type(exc).__name__})"
            ) from exc
        if response.is_error:
            raise LabelStudioError(
                f"Label Studio answered {response.status_code} to {method} {url}: {error_text(response)}",
                status=response.status_code,
                body=response.text,
            )
        if response.status_code == 204:
            return None
        try:
            return response.json()
        except ValueError as exc:
            raise LabelStudioError(
                f"Label Studio's answer to {method} {url} is not JSON; is {self.url} Label Studio?"
            ) from exc
