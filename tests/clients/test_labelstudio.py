"""clients.labelstudio: a push imports our labelstudio export into a project through Label
Studio's REST API. Label Studio cannot run here: a small real HTTP double of the calls we use
(GET /api/projects/{id}, POST /api/projects/{id}/import, GET .../imports/{id}) stands in, and
answers as Label Studio's own code does (data_import/api.py): 401 {"detail"} for a bad token,
201 with task_count / annotation_count / prediction_count, or {"import": id} when it imports
in the background."""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import pytest

from clients import ApiError, Client
from clients.labelstudio import LabelStudioError, check_label_config, label_config, push

from .conftest import PipelineRun, Segmented
from .stubs import Reply, Request, StubServer

KEY = "ls-secret-key"


@dataclass
class FakeLabelStudio:
    label_config: str
    background: bool = False  # import as Label Studio Enterprise does: {"import": id}, then poll
    imported: list[list[dict[str, Any]]] = field(default_factory=list)
    polls: int = 0

    def handle(self, request: Request) -> Reply:
        if request.headers.get("authorization") != f"Token {KEY}":
            return Reply.json(401, {"detail": "Invalid token."})
        if request.method == "GET" and (m := re.fullmatch(r"/api/projects/(\d+)", request.path)):
            if m.group(1) != "7":
                return Reply.json(404, {"detail": "Not found."})
            return Reply.json(200, {"id": 7, "title": "tools", "label_config": self.label_config})
        if request.method == "POST" and request.path == "/api/projects/7/import":
            tasks = request.json()
            if not all("image" in t.get("data", {}) for t in tasks):
                return Reply.json(400, {"detail": "Validation error", "validation_errors": {"data": ["image"]}})
            self.imported.append(tasks)
            if self.background:
                return Reply.json(201, {"import": 42})
            return Reply.json(201, self._counts(tasks))
        if request.method == "GET" and request.path == "/api/projects/7/imports/42":
            self.polls += 1
            if self.polls < 2:
                return Reply.json(200, {"id": 42, "status": "in_progress"})
            return Reply.json(200, {"id": 42, "status": "completed", **self._counts(self.imported[-1])})
        return Reply.json(404, {"detail": "Not found."})

    @staticmethod
    def _counts(tasks: list[dict[str, Any]]) -> dict[str, Any]:
        return {
            "task_count": len(tasks),
            "annotation_count": 0,
            "prediction_count": sum(len(t.get("predictions", [])) for t in tasks),
            "duration": 0.01,
            "file_upload_ids": [],
            "could_be_tasks_list": False,
            "found_formats": [],
            "data_columns": [],
        }


def arm_labels(description: dict[str, Any]) -> list[str]:
    return [str(arm["name"]) for arm in description["robot"]["arms"]]


@pytest.fixture
def fake(description: dict[str, Any]) -> FakeLabelStudio:
    """A project whose config has a brush Label per arm of the synthetic surgery."""
    return FakeLabelStudio(label_config(arm_labels(description)))


@pytest.fixture
def ls(fake: FakeLabelStudio) -> Iterator[StubServer]:
    with StubServer(fake.handle) as stub:
        yield stub


def unsigned(tasks: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The tasks with their image URLs' signature dropped (a new export may sign anew)."""
    return [{**t, "data": {**t["data"], "image": t["data"]["image"].split("?")[0]}} for t in tasks]


def test_push_imports_the_export_as_tasks_with_predictions(
    segmented: Segmented, segmented_client: Client, fake: FakeLabelStudio, ls: StubServer
) -> None:
    result = push(segmented_client, segmented.surgery_id, ls_url=ls.url, ls_token=KEY, project=7, frames="1-3")
    assert (result.task_count, result.prediction_count, result.annotation_count) == (3, 3, 0)
    assert [(r.method, r.path) for r in ls.requests] == [("GET", "/api/projects/7"), ("POST", "/api/projects/7/import")]
    assert all(r.headers["authorization"] == f"Token {KEY}" for r in ls.requests)
    # What was imported is our export, unchanged: frames 1-3, each with its arm's brush region.
    (tasks,) = fake.imported
    assert unsigned(tasks) == unsigned(segmented_client.masks.labelstudio_tasks(segmented.surgery_id, frames="1-3"))
    assert [t["data"]["frame"] for t in tasks] == [1, 2, 3]
    for task in tasks:
        assert "signature=" in task["data"]["image"]  # Label Studio fetches it without our token
        (prediction,) = task["predictions"]
        (region,) = prediction["result"]
        assert (region["from_name"], region["to_name"], region["type"]) == ("tool", "image", "brushlabels")
        assert region["value"]["brushlabels"] == segmented.labels[:1] and region["value"]["rle"]


def test_push_with_plain_links(
    segmented: Segmented, segmented_client: Client, fake: FakeLabelStudio, ls: StubServer
) -> None:
    push(segmented_client, segmented.surgery_id, ls_url=ls.url, ls_token=KEY, project=7, frames=[0], links="plain")
    (tasks,) = fake.imported
    assert tasks[0]["data"]["image"] == f"{segmented_client.base_url}/v1/surgeries/{segmented.surgery_id}/frames/0.jpg"


def test_push_in_batches_and_a_background_import(
    segmented: Segmented, segmented_client: Client, fake: FakeLabelStudio, ls: StubServer
) -> None:
    fake.background = True
    result = push(segmented_client, segmented.surgery_id, ls_url=ls.url, ls_token=KEY, project=7, batch_tasks=10)
    assert result.task_count == 5 and fake.polls == 2
    fake.background, fake.imported = False, []
    result = push(
        segmented_client, segmented.surgery_id, ls_url=ls.url + "/", ls_token=KEY, project=7, batch_tasks=2
    )
    assert [len(batch) for batch in fake.imported] == [2, 2, 1] and result.task_count == 5
    assert result.to_json()["task_count"] == 5 and len(result.to_json()["responses"]) == 3


def test_a_bad_key_or_project_is_label_studios_error(
    segmented: Segmented, segmented_client: Client, fake: FakeLabelStudio, ls: StubServer
) -> None:
    with pytest.raises(LabelStudioError, match=r"answered 401 .*: Invalid token") as caught:
        push(segmented_client, segmented.surgery_id, ls_url=ls.url, ls_token="wrong", project=7)
    assert caught.value.status == 401
    with pytest.raises(LabelStudioError, match="answered 404"):
        push(segmented_client, segmented.surgery_id, ls_url=ls.url, ls_token=KEY, project=8)
    assert fake.imported == []


def test_a_project_that_cannot_show_the_masks_is_refused_before_importing(
    segmented: Segmented, segmented_client: Client, fake: FakeLabelStudio, ls: StubServer
) -> None:
    fake.label_config = label_config(["tool"])  # a binary segmentation's label, not the arm's
    with pytest.raises(LabelStudioError, match=f"has no <Label> for '{segmented.labels[0]}'"):
        push(segmented_client, segmented.surgery_id, ls_url=ls.url, ls_token=KEY, project=7)
    fake.label_config = '<View><Image name="image" value="$image"/><Choices name="c" toName="image"/></View>'
    with pytest.raises(LabelStudioError, match='no <BrushLabels name="tool" toName="image">'):
        push(segmented_client, segmented.surgery_id, ls_url=ls.url, ls_token=KEY, project=7)
    assert fake.imported == []
    result = push(segmented_client, segmented.surgery_id, ls_url=ls.url, ls_token=KEY, project=7, check_config=False)
    assert result.task_count == 5


def test_push_of_a_pipelines_segmentation(
    pipeline: PipelineRun, pipeline_client: Client, fake: FakeLabelStudio, ls: StubServer
) -> None:
    result = push(pipeline_client, pipeline.surgery_id, ls_url=ls.url, ls_token=KEY, project=7)
    assert result.task_count == 5 and [t["data"]["frame"] for t in fake.imported[0]] == [0, 1, 2, 3, 4]


def test_server_errors_still_surface(client: Client, uploaded: str, fake: FakeLabelStudio, ls: StubServer) -> None:
    with pytest.raises(ApiError) as caught:
        push(client, uploaded, ls_url=ls.url, ls_token=KEY, project=7)
    assert caught.value.slug == "no-segmentation" and fake.imported == []


def test_unreachable_label_studio_names_its_url(segmented: Segmented, segmented_client: Client) -> None:
    with pytest.raises(LabelStudioError, match=r"cannot reach Label Studio at http://127\.0\.0\.1:9/api/projects/7"):
        push(segmented_client, segmented.surgery_id, ls_url="http://127.0.0.1:9", ls_token=KEY, project=7)


@pytest.mark.parametrize(
    ("config", "message"),
    [
        ("<View><Image", "is not XML"),
        ('<View><BrushLabels name="tool" toName="image"/></View>', 'no <Image name="image"'),
        ('<View><Image name="image" value="$img"/></View>', "reads '\\$img'"),
        ('<View><Image name="image" value="$image"/><BrushLabels name="tool" toName="img"/></View>', "bound to 'img'"),
        (
            '<View><Image name="image" value="$image"/>'
            '<BrushLabels name="tool" toName="image"><Label value="left"/></BrushLabels></View>',
            "no <Label> for 'right'",
        ),
    ],
)
def test_check_label_config_says_what_is_missing(config: str, message: str) -> None:
    with pytest.raises(LabelStudioError, match=message):
        check_label_config(config, ["left", "right"])


def test_check_label_config_accepts_ours_and_several_targets() -> None:
    check_label_config(label_config(), ["tool"])
    check_label_config(label_config(["left", "right"]), ["left", "right"])
    check_label_config(
        '<View><Image name="image" value="$image"/><BrushLabels name="tool" toName="other, image">'
        '<Label value="left"/><Label value="right"/></BrushLabels></View>',
        ["right"],
    )
