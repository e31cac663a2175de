"""The ML backend's webhook: a submitted or updated annotation of a matched task becomes that
frame's correction; everything else is acknowledged and left."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
from numpy.typing import NDArray

from server.exports.encodings import labelstudio_rle
from ssts_engine.io import decode_png

from ..exports.conftest import Segmented
from ..helpers import assert_problem
from ..testclient import TestClient

Headers = dict[str, str]
PROJECT = {"id": 3, "created_at": "2026-12-17T10:00:00.123456Z", "label_config": "<View/>"}
PROJECT_UID = "3.1797501600"  # what Label Studio's model calls name it: id, created_at in whole seconds


def token_of(headers: Headers) -> str:
    return headers["Authorization"].removeprefix("Bearer ")


def brush(mask: NDArray[np.bool_], label: str) -> dict[str, Any]:
    height, width = mask.shape
    return {
        "id": "r1", "from_name": "tag", "to_name": "image", "type": "brushlabels",
        "original_width": width, "original_height": height, "image_rotation": 0,
        "value": {"format": "rle", "rle": labelstudio_rle(mask.astype(np.uint8) * 255), "brushlabels": [label]},
    }


def event(action: str, task: dict[str, Any], result: list[dict[str, Any]], **annotation: Any) -> dict[str, Any]:
    return {
        "action": action,
        "annotation": {"id": 5, "result": result, "was_cancelled": False, "task": task["id"], **annotation},
        "task": task,
        "project": PROJECT,
    }


def send(client: TestClient, auth: Headers, body: dict[str, Any]) -> Any:
    return client.post("/labelstudio/webhook", json=body, auth=("label-studio", token_of(auth)))


def corrections(client: TestClient, auth: Headers, surgery_id: str) -> list[dict[str, Any]]:
    items: list[dict[str, Any]] = client.get(f"/v1/surgeries/{surgery_id}/corrections", headers=auth).json()["items"]
    return items


def a_fix(segmented: Segmented, frame: int) -> NDArray[np.bool_]:
    fixed = segmented.masks[frame].copy()
    fixed[:20, :30] = True  # the labeller paints a piece the network missed
    return fixed


def test_a_submitted_annotation_of_our_task_is_stored_then_updated(
    client: TestClient, auth: Headers, segmented: Segmented
) -> None:
    task = {"id": 17, "data": {"surgery": segmented.surgery_id, "frame": 3, "image": "http://x/frames/3.jpg"}}
    fixed = a_fix(segmented, 3)
    response = send(client, auth, event("ANNOTATION_CREATED", task, [brush(fixed, "tool")]))
    assert response.status_code == 200, response.text
    answer = response.json()
    assert answer["status"] == "stored" and answer["correction"]["frame"] == 3
    listed = corrections(client, auth, segmented.surgery_id)
    assert [(c["frame"], c["version"]) for c in listed] == [(3, 1)]
    assert listed[0]["source"] == "labelstudio webhook: project 3, task 17, annotation 5"
    stored = decode_png(client.get(listed[0]["mask_url"], headers=auth).content)
    np.testing.assert_array_equal(stored != 0, fixed)
    again = fixed.copy()
    again[-10:, -10:] = True
    updated = send(client, auth, event("ANNOTATION_UPDATED", task, [brush(again, "tool")]))
    assert updated.json()["correction"]["version"] == 2
    newest = decode_png(client.get(listed[0]["mask_url"], headers=auth).content)
    np.testing.assert_array_equal(newest != 0, again)


def test_what_carries_no_annotation_to_store_is_acknowledged(
    client: TestClient, auth: Headers, segmented: Segmented
) -> None:
    task = {"id": 17, "data": {"surgery": segmented.surgery_id, "frame": 3}}
    mask = a_fix(segmented, 3)
    for body, reason in [
        ({"action": "PROJECT_UPDATED", "project": PROJECT}, "PROJECT_UPDATED"),
        ({"action": "START_TRAINING", "project": PROJECT}, "START_TRAINING"),
        (event("ANNOTATION_CREATED", task, [brush(mask, "tool")], was_cancelled=True), "skipped"),
        (event("ANNOTATION_CREATED", {"id": 9, "data": {"image": "http://x/a.jpg"}}, []), "no surgery"),
        (event("ANNOTATION_CREATED", {"id": 9, "data": {"surgery": "9d6b4e0c-40a4-4b8b-8a8c-2f0f6d1e5c11",
                                                         "frame": 1}}, []), "no surgery"),
    ]:
        response = send(client, auth, body)
        assert response.status_code == 200, response.text
        assert response.json()["status"] == "ignored" and reason in response.json()["reason"]
    assert corrections(client, auth, segmented.surgery_id) == []


def test_an_annotation_event_without_its_payload_is_a_clear_problem(client: TestClient, auth: Headers) -> None:
    response = send(client, auth, {"action": "ANNOTATION_CREATED", "project": PROJECT, "annotation": {}})
    assert_problem(response, 422, "labelstudio-webhook-payload-missing", "Send payload")


def test_a_bad_annotation_stores_nothing(client: TestClient, auth: Headers, segmented: Segmented) -> None:
    task = {"id": 17, "data": {"surgery": segmented.surgery_id, "frame": 3}}
    response = send(client, auth, event("ANNOTATION_CREATED", task, [brush(a_fix(segmented, 3), "Scalpel")]))
    assert_problem(response, 422, "corrections-unknown-labels", "Scalpel")
    small = np.zeros((10, 10), bool)
    response = send(client, auth, event("ANNOTATION_CREATED", task, [brush(small, "tool")]))
    assert_problem(response, 422, "corrections-wrong-size")
    assert corrections(client, auth, segmented.surgery_id) == []


def test_a_teams_own_project_is_matched_through_its_connection(
    client: TestClient, auth: Headers, segmented: Segmented
) -> None:
    """No data.surgery or data.frame: the surgery, frame base and label names come from the
    connection's extra_params (kept by /setup under the project's uid), the frame from the file name."""
    config = ('<View><Image name="img" value="$picture"/><BrushLabels name="paint" toName="img">'
              '<Label value="Grasper"/></BrushLabels></View>')
    setup = client.post(
        "/labelstudio/setup",
        json={"project": PROJECT_UID, "schema": config,
              "extra_params": {"surgery": segmented.surgery_id, "labels": {"left": "Grasper"}, "frame_base": 1}},
        auth=("label-studio", token_of(auth)),
    )
    assert setup.status_code == 200, setup.text
    project = copy.deepcopy(PROJECT) | {"label_config": config}
    task = {"id": 40, "data": {"picture": "/data/upload/3/8f2a-frame_000004.jpg"}}  # 1-based: frame 3
    region = brush(a_fix(segmented, 3), "Grasper") | {"from_name": "paint", "to_name": "img"}
    body = event("ANNOTATION_CREATED", task, [region]) | {"project": project}
    response = send(client, auth, body)
    assert response.status_code == 200, response.text
    assert response.json()["correction"]["frame"] == 3
    assert [c["frame"] for c in corrections(client, auth, segmented.surgery_id)] == [3]
