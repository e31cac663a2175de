"""The ML backend on a team's own Label Studio project: the surgery from the connection's
extra_params, the frame from the image's name, arms mapped to the project's Labels, and a
/setup that answers the version /predict gives."""

from __future__ import annotations

import uuid
from typing import Any

import numpy as np
import pytest
from label_studio_converter.brush import decode_rle

from server.app import create_app
from server.config import Settings
from server.labelstudio.matching import frame_number

from ..exports.conftest import Segmented, two_arms  # noqa: F401  (two_arms: the fixture)
from ..helpers import assert_problem
from ..testclient import TestClient

Headers = dict[str, str]
PROJECT = "7.1765800000"


def setup(client: TestClient, auth: Headers, extra_params: Any, schema: str = "<View/>", project: str = PROJECT) -> Any:
    return client.post("/labelstudio/setup", json={"project": project, "schema": schema, "extra_params": extra_params},
                       headers=auth)


def predict(client: TestClient, auth: Headers, tasks: list[dict[str, Any]], config: str | None = None,
            project: str = PROJECT) -> list[dict[str, Any]]:
    response = client.post("/labelstudio/predict",
                           json={"tasks": tasks, "project": project, "label_config": config}, headers=auth)
    assert response.status_code == 200, response.text
    results: list[dict[str, Any]] = response.json()["results"]
    return results


def mask_of(region: dict[str, Any], height: int, width: int) -> np.ndarray:
    return np.asarray(decode_rle(region["value"]["rle"]).reshape(height, width, 4)[..., 3] == 255)


@pytest.mark.parametrize(
    ("value", "base", "frame"),
    [
        ("/data/upload/3/4f2a1b9c-frame_000013.jpg", 0, 13),
        ("https://bucket.s3.amazonaws.com/op7/00013.png?X-Amz-Signature=ab12", 0, 13),
        ("http://files.example/op7/frames/13.jpg", 0, 13),
        ("/data/local-files/?d=op7%2Fframe_14.jpeg", 1, 13),
        (f"http://ssts:8000/v1/surgeries/{uuid.uuid4()}/frames/13.jpg?expires=1&signature=x", 1, 13),  # always 0-based
        ("s3://bucket/op7/FRAME_0013.JPG", 0, 13),
        ("http://files.example/op7/cover.jpg", 0, None),
        ("http://files.example/op7/13.mp4", 0, None),
        ("/data/upload/frame_000000.jpg", 1, None),  # 1-based names start at 1
        (None, 0, None),
    ],
)
def test_the_frame_from_an_image_reference(value: str | None, base: int, frame: int | None) -> None:
    assert frame_number(value, base) == frame


def test_extra_params_give_the_surgery_of_a_teams_own_tasks(
    client: TestClient, auth: Headers, segmented: Segmented
) -> None:
    answer = setup(client, auth, {"surgery": segmented.surgery_id})
    assert answer.status_code == 200, answer.text
    assert answer.json() == {"model_version": "ssts-segmentation-v1"}
    # Tasks imported by the team: images of their own, no data.surgery, no data.frame.
    tasks = [{"id": 50 + i, "data": {"image": f"/data/upload/4/9ac3e1-frame_{i:06d}.jpg"}} for i in (1, 3, 4)]
    results = predict(client, auth, tasks)
    for i, result in zip((1, 3), results, strict=False):
        assert result["model_version"] == "ssts-segmentation-v1"
        (region,) = result["result"]
        assert np.array_equal(mask_of(region, segmented.height, segmented.width), segmented.masks[i])
    assert results[2]["result"] == [] and results[2]["model_version"] == "ssts-segmentation"  # frame 4: not segmented
    # The same project named in the text Label Studio's form keeps, 1-based file names.
    assert setup(client, auth, f'{{"surgery": "{segmented.surgery_id}", "frame_base": 1}}').status_code == 200
    (one_based,) = predict(client, auth, [{"data": {"image": "s3://op/00002.png"}}])
    assert np.array_equal(mask_of(one_based["result"][0], segmented.height, segmented.width), segmented.masks[1])


def test_the_image_key_is_the_one_the_brush_labels(client: TestClient, auth: Headers, segmented: Segmented) -> None:
    assert setup(client, auth, {"surgery": segmented.surgery_id}).status_code == 200
    config = """<View><Image name="img" value="$photo"/>
      <BrushLabels name="seg" toName="img"><Label value="Instrument"/></BrushLabels></View>"""
    (result,) = predict(client, auth, [{"data": {"photo": "frames/frame_3.png", "image": "frame_1.png"}}], config)
    (region,) = result["result"]
    assert (region["from_name"], region["to_name"], region["value"]["brushlabels"]) == ("seg", "img", ["Instrument"])
    assert np.array_equal(mask_of(region, segmented.height, segmented.width), segmented.masks[3])


def test_arms_go_to_the_projects_labels(client: TestClient, auth: Headers, two_arms: Any) -> None:  # noqa: F811
    surgery_id, labels, height, width = two_arms
    left = client.get(f"/v1/surgeries/{surgery_id}", headers=auth).json()["description"]["robot"]["arms"][0]["name"]
    tasks = [{"data": {"surgery": surgery_id, "frame": 1}}]
    by_predicted_values = f"""<View><Image name="image" value="$image"/><BrushLabels name="tool" toName="image">
      <Label value="Needle driver" predicted_values="{left}"/><Label value="Grasper" predicted_values="right,other"/>
      </BrushLabels></View>"""
    (result,) = predict(client, auth, tasks, by_predicted_values)
    got = {r["value"]["brushlabels"][0]: mask_of(r, height, width) for r in result["result"]}
    assert set(got) == {"Needle driver", "Grasper"}
    assert np.array_equal(got["Needle driver"], labels[1] == 1) and np.array_equal(got["Grasper"], labels[1] == 2)
    # The connection's mapping wins; an arm that no Label fits is left out, not sent under a wrong name.
    two = """<View><Image name="image" value="$image"/><BrushLabels name="tool" toName="image">
      <Label value="A"/><Label value="B"/></BrushLabels></View>"""
    assert setup(client, auth, {"surgery": surgery_id, "labels": {"right": "B"}}, two).status_code == 200
    (mapped,) = predict(client, auth, [{"data": {"image": "frame_000001.jpg"}}], two)
    assert [r["value"]["brushlabels"] for r in mapped["result"]] == [["B"]]
    assert np.array_equal(mask_of(mapped["result"][0], height, width), labels[1] == 2)
    # A project with one Label gets every arm under it.
    single = """<View><Image name="image" value="$image"/><BrushLabels name="tool" toName="image">
      <Label value="Tool"/></BrushLabels></View>"""
    (merged,) = predict(client, auth, tasks, single)
    assert [r["value"]["brushlabels"] for r in merged["result"]] == [["Tool"], ["Tool"]]


def test_setup_refuses_what_it_cannot_use(client: TestClient, auth: Headers, segmented: Segmented) -> None:
    for extra, where in [
        ("not json", "not JSON"), ([1], "must be a JSON object"), ({"surgery": "op-7"}, "surgery id"),
        ({"surgeon": "x"}, "unknown keys"), ({"frame_base": 2}, "frame_base"), ({"labels": ["a"]}, "labels"),
    ]:
        response = setup(client, auth, extra)
        assert_problem(response, 400, "labelstudio-extra-params-invalid")
        assert where in response.json()["detail"] and "Extra params" in response.json()["detail"]
    missing = setup(client, auth, {"surgery": str(uuid.uuid4())})
    assert_problem(missing, 404, "surgery-not-found")
    config = """<View><Image name="image" value="$image"/><BrushLabels name="tool" toName="image">
      <Label value="Tool"/></BrushLabels></View>"""
    wrong_label = setup(client, auth, {"surgery": segmented.surgery_id, "labels": {"tool": "Scalpel"}}, config)
    assert_problem(wrong_label, 400, "labelstudio-extra-params-invalid")
    assert "'Scalpel'" in wrong_label.json()["detail"]


def test_setup_answers_the_version_predict_gives(
    client: TestClient, auth: Headers, other_auth: Headers, segmented: Segmented
) -> None:
    # Connected before any prediction and with no extra_params: no surgery is known yet.
    assert setup(client, auth, None).json() == {"model_version": "ssts-segmentation"}
    predict(client, auth, [{"data": {"surgery": segmented.surgery_id, "frame": 1}}])
    # Label Studio calls /setup before each batch: now it names the version the project's tasks hold.
    assert setup(client, auth, None).json() == {"model_version": "ssts-segmentation-v1"}
    assert setup(client, auth, None, project="8.1765800001").json() == {"model_version": "ssts-segmentation"}
    assert setup(client, other_auth, None).json() == {"model_version": "ssts-segmentation"}  # organisations apart


def test_score_is_confidence_not_the_absence_of_a_tool(
    client: TestClient, auth: Headers, segmented: Segmented
) -> None:
    tasks = [{"data": {"surgery": segmented.surgery_id, "frame": i}} for i in (5, 4)]
    tool_free, unanswered = predict(client, auth, tasks)
    assert tool_free["result"] == [] and tool_free["score"] == pytest.approx(0.55)  # the stored confidence
    assert unanswered["score"] is None  # no answer: neither sure nor doubtful


def test_a_batch_over_the_cap_is_refused_and_one_within_it_streams(
    settings: Settings, client: TestClient, auth: Headers, segmented: Segmented
) -> None:
    with TestClient(create_app(settings.model_copy(update={"labelstudio_max_tasks": 4}))) as capped:
        tasks = [{"data": {"surgery": segmented.surgery_id, "frame": i}} for i in (0, 1, 2, 3)]
        within = capped.post("/labelstudio/predict", json={"tasks": tasks}, headers=auth)
        assert within.status_code == 200 and within.headers["content-type"] == "application/json"
        assert "content-length" not in within.headers  # streamed
        assert within.json()["results"] == predict(client, auth, tasks)
        over = capped.post("/labelstudio/predict", json={"tasks": [*tasks, tasks[0]]}, headers=auth)
        problem = assert_problem(over, 413, "labelstudio-too-many-tasks", "5 tasks", "at most 4")
        assert problem["limit"] == 4
