"""The service as the ML backend of a real Label Studio 1.23 (tests/clients/labelstudio_server.py):
connected as a team connects it (Basic auth, Extra params), predictions retrieved through Label
Studio's own Data Manager action, read back through its API and decoded by its converter."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import httpx
import numpy as np
import pytest
from label_studio_converter.brush import decode_rle

from clients import Client
from clients.labelstudio import label_config
from ssts_engine.synth import SyntheticSurgeryFiles

from ..server.exports.conftest import build_mask, save_segmentation
from .conftest import LiveServer
from .labelstudio_server import LabelStudioServer

pytestmark = pytest.mark.slow  # needs the session's real Label Studio
FRAMES = (0, 1, 2, 3)


@dataclass
class Surgery:
    token: str
    surgery_id: str
    arms: list[str]
    height: int
    width: int


@pytest.fixture
def surgery(server: LiveServer, synthetic: SyntheticSurgeryFiles, description: dict[str, Any]) -> Surgery:
    return segmented_surgery(server, synthetic, description)


def segmented_surgery(server: LiveServer, synthetic: SyntheticSurgeryFiles, description: dict[str, Any]) -> Surgery:
    """A surgery of its own (the tests add segmentations to it), segmented on FRAMES."""
    token = server.token()
    with Client(server.url, token) as client:
        created = client.surgeries.create(description)
        video = client.surgeries.upload_video(created.id, synthetic.video)
    height, width = int(video.info["height"]), int(video.info["width"])
    save_segmentation(server.runtime, created.id,
                      {i: build_mask(i, height, width).astype(np.uint8) for i in FRAMES}, encoding="arms")
    return Surgery(token, created.id, [str(a["name"]) for a in description["robot"]["arms"]], height, width)


def connect(ls: LabelStudioServer, project: int, server: LiveServer, token: str, extra: Any = None) -> dict[str, Any]:
    """Settings -> Model -> Connect Model, as docs/api.md says: Basic auth with the token as password."""
    with ls.api() as api:
        response = api.post("/api/ml", json={
            "url": f"{server.url}/labelstudio", "project": project, "title": "SSTS",
            "auth_method": "BASIC_AUTH", "basic_auth_user": "ssts", "basic_auth_pass": token,
            "extra_params": extra,
        })
        assert response.status_code == 201, response.text
        backend: dict[str, Any] = response.json()
        return backend


def retrieve_predictions(ls: LabelStudioServer, project: int) -> None:
    """The Data Manager's "Retrieve predictions" on every task of the project."""
    with ls.api() as api:
        response = api.post("/api/dm/actions", params={"id": "retrieve_tasks_predictions", "project": project},
                            json={"selectedItems": {"all": True, "excluded": []}})
        assert response.status_code == 200, response.text


def import_tasks(ls: LabelStudioServer, project: int, tasks: list[dict[str, Any]]) -> None:
    with ls.api() as api:
        response = api.post(f"/api/projects/{project}/import", json=tasks)
        assert response.status_code == 201, response.text


def mask_of(region: dict[str, Any]) -> np.ndarray:
    h, w = region["original_height"], region["original_width"]
    return np.asarray(decode_rle(region["value"]["rle"]).reshape(h, w, 4)[..., 3] == 255)


def test_retrieve_predictions_gives_our_masks_once_per_version(
    labelstudio: LabelStudioServer, server: LiveServer, surgery: Surgery
) -> None:
    project = labelstudio.create_project(label_config(surgery.arms), "ml backend: our export")
    with Client(server.url, surgery.token) as client:
        exported = client.masks.labelstudio_tasks(surgery.surgery_id)
    import_tasks(labelstudio, project, [{"data": t["data"]} for t in exported])  # data alone, no predictions
    backend = connect(labelstudio, project, server, surgery.token)
    assert backend["state"] == "CO", backend  # connected: /health and /setup answered
    retrieve_predictions(labelstudio, project)
    expected = {t["data"]["frame"]: t["predictions"][0] for t in exported}
    tasks = labelstudio.tasks(project)
    assert len(tasks) == len(FRAMES)
    for task in tasks:
        (prediction,) = labelstudio.predictions(task["id"])
        want = expected[task["data"]["frame"]]
        assert prediction["model_version"] == want["model_version"] == "ssts-segmentation-v1"
        assert prediction["result"] == want["result"]
        assert prediction["score"] == pytest.approx(want["score"])
    # Asked again: /setup names the version the tasks already hold, and Label Studio skips them.
    retrieve_predictions(labelstudio, project)
    assert [len(labelstudio.predictions(t["id"])) for t in tasks] == [1] * len(FRAMES)
    # A newer segmentation: its version is asked for, once.
    newer = {i: (~build_mask(i, surgery.height, surgery.width)).astype(np.uint8) for i in FRAMES}
    save_segmentation(server.runtime, surgery.surgery_id, newer, encoding="arms")
    for _ in range(2):
        retrieve_predictions(labelstudio, project)
    for task in tasks:
        versions = sorted(p["model_version"] for p in labelstudio.predictions(task["id"]))
        assert versions == ["ssts-segmentation-v1", "ssts-segmentation-v2"]
        (latest,) = [p for p in labelstudio.predictions(task["id"]) if p["model_version"].endswith("-v2")]
        assert np.array_equal(mask_of(latest["result"][0]), newer[task["data"]["frame"]] == 1)


def test_a_teams_own_project_with_extra_params(
    labelstudio: LabelStudioServer, server: LiveServer, surgery: Surgery
) -> None:
    config = f"""<View><Image name="frame" value="$img"/>
      <BrushLabels name="instruments" toName="frame">
        <Label value="Instrument" predicted_values="{",".join(surgery.arms)}" background="#ff0000"/>
        <Label value="Gauze" background="#00ff00"/>
      </BrushLabels></View>"""
    project = labelstudio.create_project(config, "ml backend: a team's own tasks")
    # The team's own images (their URLs need not open for predictions: the name gives the frame).
    import_tasks(labelstudio, project, [{"data": {"img": f"https://files.example/op7/frame_{i:06d}.jpg"}}
                                        for i in (1, 2, 9)])
    backend = connect(labelstudio, project, server, surgery.token, {"surgery": surgery.surgery_id})
    assert backend["state"] == "CO", backend
    retrieve_predictions(labelstudio, project)
    by_frame = {int(t["data"]["img"][-10:-4]): labelstudio.predictions(t["id"]) for t in labelstudio.tasks(project)}
    for frame in (1, 2):
        (prediction,) = by_frame[frame]
        assert prediction["model_version"] == "ssts-segmentation-v1"
        (region,) = prediction["result"]
        assert (region["from_name"], region["to_name"]) == ("instruments", "frame")
        assert region["value"]["brushlabels"] == ["Instrument"]
        assert np.array_equal(mask_of(region), build_mask(frame, surgery.height, surgery.width))
    (unsegmented,) = by_frame[9]
    assert unsegmented["result"] == [] and unsegmented["model_version"] == "ssts-segmentation"


def test_extra_params_it_cannot_use_are_shown_on_the_connection(
    labelstudio: LabelStudioServer, server: LiveServer, surgery: Surgery
) -> None:
    project = labelstudio.create_project(label_config(surgery.arms), "ml backend: bad extra params")
    with labelstudio.api() as api:
        response = api.post("/api/ml", json={
            "url": f"{server.url}/labelstudio", "project": project, "title": "SSTS", "auth_method": "BASIC_AUTH",
            "basic_auth_user": "ssts", "basic_auth_pass": surgery.token, "extra_params": {"surgery": "op-7"},
        })
    # Label Studio checks /setup when a model is connected and refuses the connection; it shows the
    # answer's status line only (docs/api.md says where the reason is: our log, and the answer itself).
    assert response.status_code == 400, response.text
    assert "400 Client Error" in response.text and "/labelstudio/setup" in response.text


def test_without_credentials_label_studio_cannot_connect(labelstudio: LabelStudioServer, server: LiveServer) -> None:
    project = labelstudio.create_project(label_config(["tool"]), "ml backend: no token")
    with labelstudio.api() as api:
        response = api.post("/api/ml", json={"url": f"{server.url}/labelstudio", "project": project, "title": "x"})
    assert response.status_code == 400, response.text
    assert httpx.get(f"{server.url}/labelstudio/health").status_code == 401
