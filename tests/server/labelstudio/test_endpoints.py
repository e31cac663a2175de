"""The Label Studio ML backend through HTTP: Basic auth with the token, predictions from the stored
masks decoded with Label Studio's own decoder, and an empty prediction for what it cannot answer."""

from __future__ import annotations

import base64
import uuid
from typing import Any

import numpy as np
import pytest
from label_studio_converter.brush import decode_rle
from sqlalchemy import select

from server.db.engine import transaction
from server.runtime import Runtime
from server.segmentations.models import SegmentationMask
from server.storage import LocalStorage

from ..exports.conftest import SEGMENTED, Segmented, build_mask, save_segmentation
from ..helpers import assert_problem
from ..testclient import TestClient

Headers = dict[str, str]
ROUTES = [("get", "/labelstudio/health"), ("post", "/labelstudio/setup"), ("post", "/labelstudio/predict"),
          ("post", "/labelstudio/webhook")]
EMPTY = {"model_version": "ssts-segmentation", "score": None, "result": []}


def token_of(headers: Headers) -> str:
    return headers["Authorization"].removeprefix("Bearer ")


def basic(user: str, password: str) -> Headers:
    return {"Authorization": "Basic " + base64.b64encode(f"{user}:{password}".encode()).decode()}


def exported_tasks(client: TestClient, s: Segmented, auth: Headers) -> list[dict[str, Any]]:
    response = client.get(f"/v1/surgeries/{s.surgery_id}/masks", params={"format": "labelstudio"}, headers=auth)
    assert response.status_code == 200, response.text
    tasks: list[dict[str, Any]] = response.json()
    return tasks


def as_label_studio_sends(tasks: list[dict[str, Any]]) -> dict[str, Any]:
    """A /predict body as Label Studio's api_connector makes it, with its tasks after import."""
    sent = [{"id": 100 + k, "project": 3, "data": t["data"], "meta": {}, "annotations": [], "predictions": []}
            for k, t in enumerate(tasks)]
    return {"tasks": sent, "project": "3.1765700000", "label_config": "<View/>",
            "params": {"login": None, "password": None, "context": None}}


def predict(client: TestClient, body: dict[str, Any], headers: Headers) -> list[dict[str, Any]]:
    response = client.post("/labelstudio/predict", json=body, headers=headers)
    assert response.status_code == 200, response.text
    results: list[dict[str, Any]] = response.json()["results"]
    assert len(results) == len(body["tasks"])
    return results


@pytest.mark.parametrize(("method", "path"), ROUTES)
def test_no_credentials_is_401_with_a_basic_challenge(client: TestClient, method: str, path: str) -> None:
    response = client.request(method, path, json={})
    assert_problem(response, 401, "token-missing", "Basic", "password")
    assert response.headers["www-authenticate"].startswith('Basic realm="ssts-labelstudio"')


@pytest.mark.parametrize(("method", "path"), ROUTES)
@pytest.mark.parametrize(
    "headers",
    [basic("ls", "ssts_not-a-token"), basic("ssts_not-a-token", ""), {"Authorization": "Basic !!!"},
     {"Authorization": "Basic " + base64.b64encode(b"no-colon").decode()}, {"Authorization": "Bearer ssts_nope"}],
)
def test_bad_credentials_are_401(client: TestClient, method: str, path: str, headers: Headers) -> None:
    response = client.request(method, path, json={}, headers=headers)
    assert_problem(response, 401, "token-invalid")
    assert response.headers["www-authenticate"].startswith("Basic ")


def test_health_and_setup_as_label_studio_calls_them(client: TestClient, auth: Headers) -> None:
    token = token_of(auth)
    for headers in (basic("label-studio", token), basic(token, ""), auth):
        health = client.get("/labelstudio/health", headers=headers)
        assert health.status_code == 200, health.text
        assert health.json() == {"status": "UP", "model_class": "SstsStoredMasks"}
    setup = client.post(
        "/labelstudio/setup",
        json={"project": "3.1765700000", "schema": "<View/>", "hostname": "http://ls:8080", "access_token": "x",
              "extra_params": None},
        auth=("label-studio", token),
    )
    assert setup.status_code == 200 and setup.json() == {"model_version": "ssts-segmentation"}


def test_predictions_are_the_stored_masks(client: TestClient, auth: Headers, segmented: Segmented) -> None:
    tasks = exported_tasks(client, segmented, auth)
    results = predict(client, as_label_studio_sends(tasks), basic("ls", token_of(auth)))
    for task, prediction in zip(tasks, results, strict=True):
        i = task["data"]["frame"]
        assert prediction == task["predictions"][0]  # the export's own prediction
        assert prediction["model_version"] == "ssts-segmentation-v1"
        assert prediction["score"] == pytest.approx(0.5 + i / 100)
        if i == 5:
            assert prediction["result"] == []  # segmented, no tool
            continue
        (region,) = prediction["result"]
        assert region["type"] == "brushlabels" and region["from_name"] == "tool" and region["to_name"] == "image"
        rgba = decode_rle(region["value"]["rle"]).reshape(segmented.height, segmented.width, 4)
        assert np.array_equal(rgba[..., 3] == 255, segmented.masks[i]), i


def test_predictions_come_from_the_newest_segmentation(
    client: TestClient, auth: Headers, segmented: Segmented, runtime: Runtime
) -> None:
    newer = {i: ~build_mask(i, segmented.height, segmented.width) for i in (0, 1)}
    save_segmentation(runtime, segmented.surgery_id, newer)
    tasks = [{"data": {"surgery": segmented.surgery_id, "frame": i}} for i in (0, 1, 2)]
    results = predict(client, {"tasks": tasks}, auth)
    for i, prediction in zip((0, 1), results, strict=False):
        assert prediction["model_version"] == "ssts-segmentation-v2"
        rle = prediction["result"][0]["value"]["rle"]
        rgba = decode_rle(rle).reshape(segmented.height, segmented.width, 4)
        assert np.array_equal(rgba[..., 3] == 255, newer[i])
    assert results[2] == EMPTY  # frame 2 is not in the newest segmentation


def test_what_cannot_be_answered_gets_an_empty_prediction(
    client: TestClient, auth: Headers, segmented: Segmented
) -> None:
    sid = segmented.surgery_id
    known = {"data": {"surgery": sid, "frame": 1}}
    tasks = [
        {"data": {"image": "http://elsewhere/x.jpg"}},  # not from our export
        {"id": 7},  # no data at all
        {"data": {"surgery": sid}},  # no frame
        {"data": {"surgery": "not-a-uuid", "frame": 1}},
        {"data": {"surgery": str(uuid.uuid4()), "frame": 1}},  # no such surgery
        {"data": {"surgery": sid, "frame": 4}},  # not segmented
        {"data": {"surgery": sid, "frame": True}},
        known,
        {"data": {"surgery": sid, "frame": "2"}},  # a frame given as text
    ]
    results = predict(client, {"tasks": tasks}, auth)
    assert results[:7] == [EMPTY] * 7
    assert results[7]["model_version"] == "ssts-segmentation-v1" and len(results[7]["result"]) == 1
    assert results[8]["model_version"] == "ssts-segmentation-v1"
    assert predict(client, {"tasks": []}, auth) == []


def test_another_organisation_gets_empty_predictions(
    client: TestClient, auth: Headers, other_auth: Headers, segmented: Segmented
) -> None:
    body = as_label_studio_sends(exported_tasks(client, segmented, auth))
    assert predict(client, body, basic("ls", token_of(other_auth))) == [EMPTY] * len(SEGMENTED)


def test_no_segmentation_yet_gets_empty_predictions(client: TestClient, auth: Headers, video_surgery: str) -> None:
    body = {"tasks": [{"data": {"surgery": video_surgery, "frame": 0}}]}
    assert predict(client, body, auth) == [EMPTY]


def test_a_body_that_is_not_the_protocols_is_422(client: TestClient, auth: Headers) -> None:
    response = client.post("/labelstudio/predict", json={"tasks": "all"}, headers=auth)
    assert_problem(response, 422, "invalid-request", "tasks")


def test_predictions_are_read_from_the_cache_not_the_pngs(
    client: TestClient, auth: Headers, segmented: Segmented, runtime: Runtime, storage: LocalStorage
) -> None:
    tasks = [{"data": {"surgery": segmented.surgery_id, "frame": i}} for i in SEGMENTED]
    first = predict(client, {"tasks": tasks}, auth)
    with transaction(runtime.sessions) as session:
        keys = session.scalars(
            select(SegmentationMask.storage_key).where(
                SegmentationMask.segmentation_id == uuid.UUID(segmented.segmentation_id)
            )
        ).all()
    for key in keys:
        storage.delete(key)  # a second decoding of the PNGs would fail
    assert predict(client, {"tasks": tasks}, auth) == first


def test_openapi_names_basic_auth(client: TestClient) -> None:
    schema = client.get("/openapi.json").json()
    assert schema["components"]["securitySchemes"]["LabelStudioBasic"] == {
        "type": "http", "scheme": "basic", "description": schema["components"]["securitySchemes"]
        ["LabelStudioBasic"]["description"],
    }
    for path, item in schema["paths"].items():
        if path.startswith("/labelstudio/"):
            for op in item.values():
                assert op["security"] == [{"LabelStudioBasic": []}], path
                assert {"401", "422"} <= set(op["responses"]), path


def test_regions_name_the_projects_brush_and_image(client: TestClient, auth: Headers, segmented: Segmented) -> None:
    config = """<View><Image name="frame" value="$image"/>
      <BrushLabels name="instruments" toName="frame"><Label value="tool"/></BrushLabels></View>"""
    tasks = [{"data": {"surgery": segmented.surgery_id, "frame": 1}}]
    (renamed,) = predict(client, {"tasks": tasks, "label_config": config}, auth)
    (region,) = renamed["result"]
    assert (region["from_name"], region["to_name"]) == ("instruments", "frame")
    for other in ("<View><Image name='x' value='$image'/></View>", "not xml <", None):
        (default,) = predict(client, {"tasks": tasks, "label_config": other}, auth)
        assert (default["result"][0]["from_name"], default["result"][0]["to_name"]) == ("tool", "image")
        assert default["result"][0]["value"] == region["value"]
