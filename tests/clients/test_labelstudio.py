"""clients.labelstudio against a real Label Studio 1.23 (tests/clients/labelstudio_server.py,
one for the session): pushes with a legacy token and with a Personal Access Token, predictions
read back through Label Studio's own API and decoded by its converter, re-pushes that update
instead of copying, and Label Studio's own refusals.

A stand-in (tests/clients/stubs.py) answers only what the real one cannot show here: an
import that runs in the background (`{"import": id}`, as Label Studio Enterprise answers; the
Community edition imports at once) and a connection cut mid-answer."""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import httpx
import numpy as np
import pytest
from label_studio_converter.brush import decode_rle

from clients import ApiError, Client
from clients.labelstudio import (
    LabelStudioAuth,
    LabelStudioError,
    check_label_config,
    label_config,
    push,
    token_kind,
)
from ssts_engine.synth import SyntheticSurgeryFiles

from ..server.exports.conftest import build_mask, save_segmentation
from .conftest import LiveServer, PipelineRun, Segmented
from .labelstudio_server import LabelStudioServer
from .stubs import Reply, Request, StubServer

slow = pytest.mark.slow  # needs the session's real Label Studio


def arm_labels(description: dict[str, Any]) -> list[str]:
    return [str(arm["name"]) for arm in description["robot"]["arms"]]


@pytest.fixture
def project(labelstudio: LabelStudioServer, description: dict[str, Any]) -> int:
    """A new project whose config has a brush Label per arm of the synthetic surgery."""
    return labelstudio.create_project(label_config(arm_labels(description)))


def unsigned_data(data: dict[str, Any]) -> dict[str, Any]:
    """A task's data with its image link's query dropped (a later export may sign anew)."""
    return {**data, "image": str(data["image"]).split("?")[0]}


def unsigned(tasks: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The tasks with their image links' query dropped."""
    return [{**t, "data": unsigned_data(t["data"])} for t in tasks]


def ours(predictions: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [p for p in predictions if str(p["model_version"]).startswith("ssts-segmentation")]


class Requests:
    """An httpx client that records every request it sends (those of the auth flow too)."""

    def __init__(self) -> None:
        self.sent: list[httpx.Request] = []
        self.http = httpx.Client(timeout=60, event_hooks={"request": [self.sent.append]})

    def paths(self, method: str | None = None) -> list[str]:
        return [r.url.path for r in self.sent if method is None or r.method == method]


@pytest.fixture
def requests() -> Iterator[Requests]:
    recorder = Requests()
    with recorder.http:
        yield recorder


@slow
def test_push_with_a_legacy_token_reads_back_bit_exact(
    labelstudio: LabelStudioServer, project: int, segmented: Segmented, segmented_client: Client
) -> None:
    result = push(
        segmented_client, segmented.surgery_id, ls_url=labelstudio.url, ls_token=labelstudio.legacy_token,
        project=project, frames="1-3",
    )
    assert (result.created, result.updated, result.prediction_count, result.annotation_count) == (3, 0, 3, 0)
    export = {t["data"]["frame"]: t for t in segmented_client.masks.labelstudio_tasks(segmented.surgery_id, "1-3")}
    tasks = labelstudio.tasks(project)
    assert [t["data"]["frame"] for t in tasks] == [1, 2, 3]
    for task in tasks:
        frame = task["data"]["frame"]
        assert unsigned_data(task["data"]) == unsigned_data(export[frame]["data"])
        # Label Studio fetches the image without our token: the link is signed and opens.
        image = httpx.get(task["data"]["image"])
        assert image.status_code == 200 and image.headers["content-type"] == "image/jpeg"
        (prediction,) = labelstudio.predictions(task["id"])
        (expected,) = export[frame]["predictions"]
        assert prediction["model_version"] == expected["model_version"]
        assert prediction["result"] == expected["result"]  # through Label Studio's database and API, unchanged
        (region,) = prediction["result"]
        assert region["value"]["brushlabels"] == segmented.labels[:1]
        height, width = region["original_height"], region["original_width"]
        mask = decode_rle(region["value"]["rle"]).reshape(height, width, 4)[..., 3]
        assert np.array_equal(mask, build_mask(frame, height, width).astype(np.uint8) * 255)


@slow
def test_push_with_a_personal_access_token(
    labelstudio: LabelStudioServer, project: int, segmented: Segmented, segmented_client: Client, requests: Requests
) -> None:
    assert (token_kind(labelstudio.pat), token_kind(labelstudio.legacy_token)) == ("pat", "legacy")
    # Label Studio refuses a PAT sent as it is: it is a refresh token, to exchange.
    as_legacy = httpx.get(
        f"{labelstudio.url}/api/projects/{project}", headers={"Authorization": f"Token {labelstudio.pat}"}
    )
    assert as_legacy.status_code == 401
    result = push(
        segmented_client, segmented.surgery_id, ls_url=labelstudio.url, ls_token=labelstudio.pat, project=project,
        frames="0-1", http_client=requests.http,
    )
    assert (result.created, result.prediction_count) == (2, 2) and len(labelstudio.tasks(project)) == 2
    first, *calls = requests.sent
    assert (first.method, first.url.path) == ("POST", "/api/token/refresh/")  # one exchange for the whole push
    assert all(r.url.path != "/api/token/refresh/" for r in calls)
    bearers = {r.headers["authorization"] for r in calls}
    (bearer,) = bearers
    assert bearer.startswith("Bearer ") and token_kind(bearer.removeprefix("Bearer ")) == "access"


@slow
def test_a_pats_access_token_is_renewed_when_it_expires_or_is_refused(
    labelstudio: LabelStudioServer, project: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    auth = LabelStudioAuth(labelstudio.url, labelstudio.pat)
    recorder = Requests()
    with httpx.Client(base_url=labelstudio.url, auth=auth, event_hooks={"request": [recorder.sent.append]}) as http:
        assert http.get(f"/api/projects/{project}").status_code == 200
        assert http.get(f"/api/projects/{project}").status_code == 200
        assert recorder.paths() == ["/api/token/refresh/", f"/api/projects/{project}", f"/api/projects/{project}"]
        # Label Studio's access tokens live 5 minutes: past their `exp`, a new one is fetched first.
        later = time.time() + 301
        monkeypatch.setattr("clients.labelstudio._auth.time.time", lambda: later)
        assert http.get(f"/api/projects/{project}").status_code == 200
        assert recorder.paths()[3:] == ["/api/token/refresh/", f"/api/projects/{project}"]
        monkeypatch.undo()
        # An access token Label Studio refuses (here: one it did not sign) gets one renewal and a retry.
        access = recorder.sent[-1].headers["authorization"].removeprefix("Bearer ")
        auth._access = access[:-6] + ("AAAAAA" if not access.endswith("AAAAAA") else "BBBBBB")
        assert http.get(f"/api/projects/{project}").status_code == 200
        assert recorder.paths()[5:] == [f"/api/projects/{project}", "/api/token/refresh/", f"/api/projects/{project}"]


@dataclass(frozen=True)
class TwoVersions:
    """A surgery of its own with two segmentations: frames 0-2, then (newer) frames 0-4 mirrored."""

    token: str
    surgery_id: str
    first_id: str
    second_id: str


@pytest.fixture(scope="module")
def two_versions(server: LiveServer, synthetic: SyntheticSurgeryFiles, description: dict[str, Any]) -> TwoVersions:
    token = server.token()
    with Client(server.url, token) as client:
        surgery = client.surgeries.create(description)
        video = client.surgeries.upload_video(surgery.id, synthetic.video)
    height, width = int(video.info["height"]), int(video.info["width"])
    first = {i: build_mask(i, height, width).astype(np.uint8) for i in range(3)}
    second = {i: np.fliplr(build_mask(i, height, width)).astype(np.uint8) for i in range(5)}
    first_id = save_segmentation(server.runtime, surgery.id, first, encoding="arms")
    second_id = save_segmentation(server.runtime, surgery.id, second, encoding="arms")
    return TwoVersions(token, surgery.id, first_id, second_id)


@slow
def test_a_re_push_updates_the_tasks_and_replaces_only_our_predictions(
    labelstudio: LabelStudioServer, project: int, server: LiveServer, two_versions: TwoVersions
) -> None:
    sid = two_versions.surgery_id
    with Client(server.url, two_versions.token) as client:
        kwargs: dict[str, Any] = {"ls_url": labelstudio.url, "ls_token": labelstudio.pat, "project": project}
        first = push(client, sid, segmentation_id=two_versions.first_id, links="plain", **kwargs)
        assert (first.created, first.updated) == (3, 0)
        before = labelstudio.tasks(project)
        (old,) = ours(labelstudio.predictions(before[0]["id"]))
        # A labeller's annotation and another model's prediction on frame 1 stay through the re-push.
        region = labelstudio.predictions(before[1]["id"])[0]["result"]
        with labelstudio.api() as api:
            task_id = before[1]["id"]
            api.post("/api/predictions", json={"task": task_id, "model_version": "other-model", "result": region})
            api.post(f"/api/tasks/{task_id}/annotations", json={"result": region}).raise_for_status()
        second = push(client, sid, **kwargs)  # the newest segmentation, signed links
        assert (second.created, second.updated, second.prediction_count) == (2, 3, 5)
        export = {t["data"]["frame"]: t for t in client.masks.labelstudio_tasks(sid)}
        again = push(client, sid, **kwargs)
    assert (again.created, again.updated) == (0, 5)
    after = labelstudio.tasks(project)
    assert [t["data"]["frame"] for t in after] == [0, 1, 2, 3, 4]  # no copies
    assert [t["id"] for t in after[:3]] == [t["id"] for t in before]  # the same tasks, updated
    for task in after:
        frame = task["data"]["frame"]
        assert "signature=" in task["data"]["image"]  # fresh data: the plain links are gone
        assert unsigned_data(task["data"]) == unsigned_data(export[frame]["data"])
        (prediction,) = ours(labelstudio.predictions(task["id"]))
        (expected,) = export[frame]["predictions"]
        assert prediction["model_version"] == expected["model_version"] != old["model_version"]
        assert prediction["result"] == expected["result"]
    kept = labelstudio.predictions(before[1]["id"])
    assert [p["model_version"] for p in kept if p not in ours(kept)] == ["other-model"]
    with labelstudio.api() as api:
        assert len(api.get(f"/api/tasks/{before[1]['id']}/annotations").json()) == 1


@slow
def test_public_url_moves_the_links_and_their_signatures_still_open_the_frames(
    labelstudio: LabelStudioServer, project: int, segmented: Segmented, segmented_client: Client, server: LiveServer
) -> None:
    proxy = "https://labelling.example.org/ssts"
    push(
        segmented_client, segmented.surgery_id, ls_url=labelstudio.url, ls_token=labelstudio.legacy_token,
        project=project, frames=[0], public_url=proxy + "/",
    )
    (task,) = labelstudio.tasks(project)
    image = task["data"]["image"]
    assert re.fullmatch(
        rf"{re.escape(proxy)}/v1/surgeries/{segmented.surgery_id}/frames/0\.jpg\?expires=\d+&signature=[\w-]+", image
    )
    # Behind the proxy, the server sees the path below the prefix: the signature opens the frame there.
    served = httpx.get(server.url + image.removeprefix(proxy))
    assert served.status_code == 200 and served.headers["content-type"] == "image/jpeg"
    with pytest.raises(ValueError, match="not the SSTS server's address"):
        push(
            segmented_client, segmented.surgery_id, ls_url=labelstudio.url, ls_token=labelstudio.legacy_token,
            project=project, public_url="labelling.example.org",
        )


@slow
def test_bad_tokens_and_projects_are_label_studios_own_refusals(
    labelstudio: LabelStudioServer, project: int, segmented: Segmented, segmented_client: Client
) -> None:
    def push_with(token: str, to: int = project) -> None:
        push(segmented_client, segmented.surgery_id, ls_url=labelstudio.url, ls_token=token, project=to)

    with pytest.raises(LabelStudioError, match=r"answered 401 to GET .*: Invalid token") as caught:
        push_with("0123456789abcdef0123456789abcdef01234567")
    assert caught.value.status == 401
    forged = labelstudio.pat[:-6] + ("AAAAAA" if not labelstudio.pat.endswith("AAAAAA") else "BBBBBB")
    with pytest.raises(LabelStudioError, match=r"refused the personal access token: POST .* answered 401: Token is"):
        push_with(forged)
    with pytest.raises(LabelStudioError, match=r"answered 404 to GET .*/api/projects/999999"):
        push_with(labelstudio.pat, to=999999)
    assert labelstudio.tasks(project) == []


@slow
def test_a_project_that_cannot_show_the_masks_is_refused_before_importing(
    labelstudio: LabelStudioServer, segmented: Segmented, segmented_client: Client
) -> None:
    binary = labelstudio.create_project(label_config(["tool"]))  # a binary segmentation's label, not the arm's
    choices = labelstudio.create_project(
        '<View><Image name="image" value="$image"/>'
        '<Choices name="c" toName="image"><Choice value="a"/></Choices></View>'
    )

    def push_to(to: int, check_config: bool = True) -> None:
        push(
            segmented_client, segmented.surgery_id, ls_url=labelstudio.url, ls_token=labelstudio.pat, project=to,
            check_config=check_config,
        )

    with pytest.raises(LabelStudioError, match=f"has no <Label> for '{segmented.labels[0]}'"):
        push_to(binary)
    with pytest.raises(LabelStudioError, match='no <BrushLabels name="tool" toName="image">'):
        push_to(choices)
    # Unchecked, Label Studio itself refuses the predictions (it validates them against the config).
    refused = r"answered 400 to POST .*/import: .*Invalid value for control 'tool'\. Got: .*'rle': \[\.\.\.\]"
    with pytest.raises(LabelStudioError, match=refused):
        push_to(binary, check_config=False)
    assert labelstudio.tasks(binary) == labelstudio.tasks(choices) == []


@slow
def test_push_in_batches(
    labelstudio: LabelStudioServer, project: int, segmented: Segmented, segmented_client: Client, requests: Requests
) -> None:
    result = push(
        segmented_client, segmented.surgery_id, ls_url=labelstudio.url + "/", ls_token=labelstudio.legacy_token,
        project=project, batch_tasks=2, http_client=requests.http,
    )
    assert requests.paths("POST") == [f"/api/projects/{project}/import"] * 3
    assert (result.created, len(result.responses), result.to_json()["task_count"]) == (5, 3, 5)
    assert len(labelstudio.tasks(project)) == 5


@slow
def test_push_of_a_pipelines_segmentation(
    labelstudio: LabelStudioServer, project: int, pipeline: PipelineRun, pipeline_client: Client
) -> None:
    result = push(
        pipeline_client, pipeline.surgery_id, ls_url=labelstudio.url, ls_token=labelstudio.pat, project=project
    )
    assert result.created == 5
    assert [t["data"]["frame"] for t in labelstudio.tasks(project)] == [0, 1, 2, 3, 4]


@slow
def test_server_errors_still_surface(
    labelstudio: LabelStudioServer, project: int, client: Client, uploaded: str
) -> None:
    with pytest.raises(ApiError) as caught:
        push(client, uploaded, ls_url=labelstudio.url, ls_token=labelstudio.legacy_token, project=project)
    assert caught.value.slug == "no-segmentation" and labelstudio.tasks(project) == []


def test_unreachable_label_studio_names_its_url(segmented: Segmented, segmented_client: Client) -> None:
    with pytest.raises(LabelStudioError, match=r"cannot reach Label Studio at http://127\.0\.0\.1:9/api/projects/7"):
        push(segmented_client, segmented.surgery_id, ls_url="http://127.0.0.1:9", ls_token="key", project=7)


class BackgroundImports:
    """What the real Label Studio here cannot show: Enterprise's background import (`{"import":
    id}`, then polled), and an answer cut short. Answers as Label Studio's code does
    (data_import/api.py, data_manager/api.py)."""

    def __init__(self, config: str) -> None:
        self.config = config
        self.imported: list[list[dict[str, Any]]] = []
        self.polls = 0
        self.cut_import = False

    def handle(self, request: Request) -> Reply:
        if request.method == "GET" and request.path == "/api/projects/7":
            return Reply.json(200, {"id": 7, "label_config": self.config})
        if request.method == "GET" and request.path.startswith("/api/tasks/?"):
            return Reply.json(200, {"total": 0, "total_annotations": 0, "total_predictions": 0, "tasks": []})
        if request.method == "POST" and request.path == "/api/projects/7/import":
            if self.cut_import:
                return Reply(201, b'{"task_count": 5, "annot', declared_length=400)
            self.imported.append(request.json())
            return Reply.json(201, {"import": 42})
        if request.method == "GET" and request.path == "/api/projects/7/imports/42":
            self.polls += 1
            if self.polls < 2:
                return Reply.json(200, {"id": 42, "status": "in_progress"})
            tasks = self.imported[-1]
            return Reply.json(
                200, {"id": 42, "status": "completed", "task_count": len(tasks), "prediction_count": len(tasks)}
            )
        return Reply.json(404, {"detail": "Not found."})


def test_a_background_import_is_followed_and_a_cut_answer_is_an_error(
    segmented: Segmented, segmented_client: Client, description: dict[str, Any]
) -> None:
    stand_in = BackgroundImports(label_config(arm_labels(description)))
    with StubServer(stand_in.handle) as ls:
        result = push(segmented_client, segmented.surgery_id, ls_url=ls.url, ls_token="key", project=7)
        assert (result.created, result.prediction_count, stand_in.polls) == (5, 5, 2)
        assert all(r.headers["authorization"] == "Token key" for r in ls.requests)
        stand_in.cut_import = True
        with pytest.raises(LabelStudioError, match=r"connection to Label Studio at .*/api/projects/7/import failed"):
            push(segmented_client, segmented.surgery_id, ls_url=ls.url, ls_token="key", project=7)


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


@pytest.mark.parametrize(
    ("token", "kind"),
    [
        ("0123456789abcdef0123456789abcdef01234567", "legacy"),
        ("a.b.c", "legacy"),
        ("eyJhbGciOiJIUzI1NiJ9.eyJ0b2tlbl90eXBlIjoicmVmcmVzaCJ9.c2ln", "pat"),
        ("eyJhbGciOiJIUzI1NiJ9.eyJ0b2tlbl90eXBlIjoiYWNjZXNzIn0.c2ln", "access"),
        ("eyJhbGciOiJIUzI1NiJ9.WyJyZWZyZXNoIl0.c2ln", "legacy"),  # a payload that is not an object
    ],
)
def test_token_kind_by_form(token: str, kind: str) -> None:
    assert token_kind(token) == kind
