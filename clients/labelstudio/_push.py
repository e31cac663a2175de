"""`push`: a surgery's masks into a Label Studio project, as tasks with predictions; pushed
again, the same tasks are brought up to date instead of copied."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, TypeVar
from urllib.parse import urlsplit

import httpx

from ..client import Client
from ..exports import Frames
from ._api import LabelStudio
from ._config import check_label_config, used_labels

# Label Studio refuses a POST over 250k tasks or 200 MB; a frame's brush RLE is a few tens of kB.
BATCH_TASKS = 500
# A task's data is changed one task a call (Label Studio has no bulk update): a few at once.
WORKERS = 4
# Our predictions' model_version: `ssts-segmentation-v{N}` from the export, `ssts-segmentation`
# from the ML backend. A push replaces these and leaves other models' predictions alone.
SSTS_MODEL_VERSION = "ssts-segmentation"
# Label Studio cuts a task's `predictions_model_versions` at 500 characters.
_VERSIONS_LIMIT = 500
_FRAMES_PATH = "/v1/surgeries/"

T = TypeVar("T")


@dataclass(frozen=True)
class PushResult:
    """What a push did in the project."""

    project: int
    created: int  # tasks imported (frames the project did not hold)
    updated: int  # tasks the project held (same surgery and frame): new data, SSTS predictions replaced
    prediction_count: int  # predictions added, to new and updated tasks
    annotation_count: int | None  # as Label Studio reported of the imports
    responses: list[dict[str, Any]] = field(repr=False, compare=False)

    @property
    def task_count(self) -> int:
        return self.created + self.updated

    def to_json(self) -> dict[str, Any]:
        return {
            "project": self.project,
            "task_count": self.task_count,
            "created": self.created,
            "updated": self.updated,
            "prediction_count": self.prediction_count,
            "annotation_count": self.annotation_count,
            "responses": self.responses,
        }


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
    public_url: str | None = None,
    check_config: bool = True,
    batch_tasks: int = BATCH_TASKS,
    workers: int = WORKERS,
    http_client: httpx.Client | None = None,
) -> PushResult:
    """Put the surgery's masks (the newest segmentation, or `segmentation_id`) into Label Studio
    project `project` as tasks with predictions.

    Frames the project holds already (a task of the same `data.surgery` and `data.frame`) are
    updated: their `data` replaced (fresh links) and their SSTS predictions (model_version
    `ssts-segmentation...`) replaced by this segmentation's; the others are imported.

    The tasks' images are frame URLs on the SSTS server, signed links by default, which Label
    Studio fetches without a token until they expire; `links="plain"` gives bare URLs, which
    need the token (a proxy that adds it). `public_url` is the SSTS server's address as the
    labellers' browsers reach it (a proxy, TLS, another host): the links are moved onto it.

    Raises:
        LabelStudioError: Label Studio refused or cannot be reached, or (with `check_config`)
            the project's labelling config has no BrushLabels `tool` on Image `image`.
        ApiError: the SSTS server refused the export (no segmentation, bad frames, ...).
        ValueError: `public_url` is not an http(s) address.
    """
    base = public_base(public_url) if public_url is not None else None
    with LabelStudio(ls_url, ls_token, http_client=http_client) as ls:
        # The project first: a wrong URL, token or project fails before the export is fetched.
        config = str(ls.project(project).get("label_config") or "") if check_config else None
        tasks = client.masks.labelstudio_tasks(surgery_id, frames, segmentation_id, links)
        if base is not None:
            tasks = with_public_url(tasks, base)
        if config is not None:
            check_label_config(config, used_labels(tasks), project=project)
        surgery = str(tasks[0]["data"]["surgery"]) if tasks else surgery_id
        held = _by_frame(ls.surgery_tasks(project, surgery))
        new = [t for t in tasks if _frame(t) not in held]
        matched = [(task, old) for task in tasks for old in held.get(_frame(task), [])]
        responses = [ls.import_tasks(project, batch) for batch in _batches(new, batch_tasks)]
        added = _update(ls, project, matched, batch_tasks, workers)
    return PushResult(
        project=project,
        created=sum(int(r.get("task_count") or 0) for r in responses),
        updated=len(matched),
        prediction_count=added + sum(int(r.get("prediction_count") or 0) for r in responses),
        annotation_count=_sum(r.get("annotation_count") for r in responses),
        responses=responses,
    )


def public_base(url: str) -> str:
    """`url` checked as the base of the SSTS server's links (`https://host[/prefix]`), without a trailing /.

    Raises:
        ValueError: not an http(s) URL with a host, or one with a query or fragment.
    """
    parts = urlsplit(url)
    if parts.scheme not in ("http", "https") or not parts.netloc or parts.query or parts.fragment:
        raise ValueError(
            f"the public URL {url!r} is not the SSTS server's address: give http(s)://HOST[:PORT][/PREFIX], "
            "without /v1, a query or a fragment"
        )
    return url.rstrip("/")


def with_public_url(tasks: Iterable[dict[str, Any]], base: str) -> list[dict[str, Any]]:
    """The tasks with their image links moved onto `base`: what comes before `/v1/surgeries/`
    is replaced. A link's signature covers its path and query only, so it stays valid."""
    moved = []
    for task in tasks:
        image = str(task["data"]["image"])
        cut = image.find(_FRAMES_PATH)
        if cut < 0:
            raise ValueError(f"the task's image {image!r} is not a frame URL of an SSTS server")
        moved.append({**task, "data": {**task["data"], "image": base + image[cut:]}})
    return moved


def _update(
    ls: LabelStudio, project: int, matched: Sequence[tuple[dict[str, Any], dict[str, Any]]], batch: int, workers: int
) -> int:
    """Bring tasks the project holds up to date; the number of predictions added."""
    if not matched:
        return 0
    held = {int(old["id"]): _held_predictions(old) for _, old in matched}
    only_ours = [task_id for task_id, kind in held.items() if kind == "ours"]
    to_look_at = [task_id for task_id, kind in held.items() if kind == "unknown"]
    for ids in _batches(only_ours, 1000):
        ls.delete_task_predictions(project, ids)
    _parallel(lambda task_id: _delete_ours(ls, task_id), to_look_at, workers)
    stale = [(int(old["id"]), task["data"]) for task, old in matched if old.get("data") != task["data"]]
    _parallel(lambda pair: ls.update_task_data(*pair), stale, workers)
    predictions = [{**p, "task": int(old["id"])} for task, old in matched for p in task.get("predictions") or []]
    return sum(ls.import_predictions(project, part) for part in _batches(predictions, batch))


def _held_predictions(task: dict[str, Any]) -> str:
    """What a listed task holds, by its `predictions_model_versions` (comma-joined): `none`,
    `ours` (only SSTS predictions) or `unknown` (another model's too, or a list that is empty
    or cut short while the task counts predictions): then each prediction is looked at."""
    versions = str(task.get("predictions_model_versions") or "")
    if not versions:
        return "none" if int(task.get("total_predictions") or 0) == 0 else "unknown"
    if len(versions) < _VERSIONS_LIMIT and all(v.strip().startswith(SSTS_MODEL_VERSION) for v in versions.split(",")):
        return "ours"
    return "unknown"


def _delete_ours(ls: LabelStudio, task_id: int) -> None:
    for prediction in ls.predictions(task_id):
        if str(prediction.get("model_version") or "").startswith(SSTS_MODEL_VERSION):
            ls.delete_prediction(int(prediction["id"]))


def _frame(task: dict[str, Any]) -> object:
    return (task.get("data") or {}).get("frame")


def _by_frame(tasks: Iterable[dict[str, Any]]) -> dict[object, list[dict[str, Any]]]:
    found: dict[object, list[dict[str, Any]]] = {}
    for task in tasks:
        found.setdefault(_frame(task), []).append(task)
    return found


def _batches(items: Sequence[T], size: int) -> list[Sequence[T]]:
    return [items[i : i + size] for i in range(0, len(items), size)]


def _parallel(fn: Callable[[T], object], items: Sequence[T], workers: int) -> None:
    """`fn` on each item, `workers` at a time; the first error stops what has not started."""
    if not items:
        return
    pool = ThreadPoolExecutor(max_workers=max(1, min(workers, len(items))))
    try:
        for _ in pool.map(fn, items):
            pass
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _sum(values: Iterable[Any]) -> int | None:
    numbers = [int(v) for v in values if v is not None]
    return sum(numbers) if numbers else None
