"""A real Label Studio 1.23 sends its labellers' annotations to the service's webhook
(tests/clients/labelstudio_server.py): submitted and updated annotations become the frames'
corrections, as docs/api.md sets it up (the model connection's own webhook, or a project webhook)."""

from __future__ import annotations

import base64
import time
from typing import Any
from urllib.parse import urlsplit, urlunsplit

import httpx
import numpy as np
import pytest

from clients import Client
from clients.labelstudio import label_config
from server.exports.encodings import labelstudio_rle
from ssts_engine.io import decode_png
from ssts_engine.synth import SyntheticSurgeryFiles

from .conftest import LiveServer
from .labelstudio_server import LabelStudioServer
from .test_labelstudio_backend import Surgery, import_tasks, segmented_surgery

pytestmark = pytest.mark.slow  # needs the session's real Label Studio


@pytest.fixture
def surgery(server: LiveServer, synthetic: SyntheticSurgeryFiles, description: dict[str, Any]) -> Surgery:
    return segmented_surgery(server, synthetic, description)


def with_credentials(url: str, token: str) -> str:
    """`url` with `ssts:<token>@` before its host: Label Studio sends it as Basic auth to the model
    and to the webhook it creates for the model."""
    parts = urlsplit(url)
    return urlunsplit(parts._replace(netloc=f"ssts:{token}@{parts.netloc}"))


def painted(surgery: Surgery, frame: int) -> np.ndarray:
    mask = np.zeros((surgery.height, surgery.width), bool)
    mask[40 + 10 * frame : 120 + 10 * frame, 60:200] = True
    return mask


def annotate(ls: LabelStudioServer, task_id: int, mask: np.ndarray, arm: str) -> int:
    """A labeller's submitted brush annotation (Label Studio's API, as its editor posts it)."""
    region = {
        "id": "fix", "from_name": "tool", "to_name": "image", "type": "brushlabels",
        "original_width": mask.shape[1], "original_height": mask.shape[0], "image_rotation": 0,
        "value": {"format": "rle", "rle": labelstudio_rle(mask.astype(np.uint8) * 255), "brushlabels": [arm]},
    }
    with ls.api() as api:
        response = api.post(f"/api/tasks/{task_id}/annotations", json={"result": [region]})
        assert response.status_code == 201, response.text
        return int(response.json()["id"])


def corrected(server: LiveServer, surgery: Surgery, frame: int, version: int) -> np.ndarray:
    """The frame's stored correction once it reaches `version` (Label Studio posts as it saves)."""
    deadline = time.monotonic() + 30
    with Client(server.url, surgery.token) as client:
        while True:
            found = {c.frame: c for c in client.corrections.list(surgery.surgery_id)}
            if frame in found and found[frame].version >= version:
                assert found[frame].version == version
                return decode_png(client.corrections.mask(surgery.surgery_id, frame)) != 0
            assert time.monotonic() < deadline, f"no correction v{version} of frame {frame}: {found}"
            time.sleep(0.2)


def our_tasks(ls: LabelStudioServer, server: LiveServer, surgery: Surgery, title: str) -> tuple[int, dict[int, int]]:
    project = ls.create_project(label_config(surgery.arms), title)
    with Client(server.url, surgery.token) as client:
        exported = client.masks.labelstudio_tasks(surgery.surgery_id)
    import_tasks(ls, project, [{"data": t["data"]} for t in exported])
    return project, {int(t["data"]["frame"]): int(t["id"]) for t in ls.tasks(project)}


def test_the_model_connections_own_webhook_stores_submitted_and_updated_annotations(
    labelstudio: LabelStudioServer, server: LiveServer, surgery: Surgery
) -> None:
    project, tasks = our_tasks(labelstudio, server, surgery, "webhook: the model's own")
    with labelstudio.api() as api:
        # The token in the connection's URL: Label Studio sends it to /predict and to the webhook
        # it creates at <url>/webhook when the model is connected.
        response = api.post("/api/ml", json={
            "url": with_credentials(f"{server.url}/labelstudio", surgery.token), "project": project, "title": "SSTS",
        })
        assert response.status_code == 201, response.text
        hooks = api.get("/api/webhooks", params={"project": project}).json()
    assert [h["url"].rsplit("@", 1)[-1] for h in hooks] == [f"{urlsplit(server.url).netloc}/labelstudio/webhook"]
    mask = painted(surgery, 2)
    annotation = annotate(labelstudio, tasks[2], mask, surgery.arms[0])
    np.testing.assert_array_equal(corrected(server, surgery, 2, 1), mask)
    # The labeller fixes it again: the update is the frame's next version.
    mask[:30, :30] = True
    region = {"id": "fix", "from_name": "tool", "to_name": "image", "type": "brushlabels",
              "original_width": mask.shape[1], "original_height": mask.shape[0], "image_rotation": 0,
              "value": {"format": "rle", "rle": labelstudio_rle(mask.astype(np.uint8) * 255),
                        "brushlabels": [surgery.arms[0]]}}
    with labelstudio.api() as api:
        response = api.patch(f"/api/annotations/{annotation}", json={"result": [region]})
        assert response.status_code == 200, response.text
    np.testing.assert_array_equal(corrected(server, surgery, 2, 2), mask)
    with Client(server.url, surgery.token) as client:
        (only,) = client.corrections.list(surgery.surgery_id)
    assert only.source.startswith(f"labelstudio webhook: project {project}, task {tasks[2]}")


def test_a_project_webhook_with_the_token_in_a_header(
    labelstudio: LabelStudioServer, server: LiveServer, surgery: Surgery
) -> None:
    project, tasks = our_tasks(labelstudio, server, surgery, "webhook: a project webhook")
    basic = base64.b64encode(f"ssts:{surgery.token}".encode()).decode()
    with labelstudio.api() as api:
        response = api.post("/api/webhooks", json={
            "project": project, "url": f"{server.url}/labelstudio/webhook", "send_payload": True,
            "send_for_all_actions": False, "actions": ["ANNOTATION_CREATED", "ANNOTATION_UPDATED"],
            "headers": {"Authorization": f"Basic {basic}"},
        })
        assert response.status_code == 201, response.text
    mask = painted(surgery, 1)
    annotate(labelstudio, tasks[1], mask, surgery.arms[0])
    np.testing.assert_array_equal(corrected(server, surgery, 1, 1), mask)


def test_without_the_token_nothing_is_stored(
    labelstudio: LabelStudioServer, server: LiveServer, surgery: Surgery
) -> None:
    project, tasks = our_tasks(labelstudio, server, surgery, "webhook: no token")
    with labelstudio.api() as api:
        response = api.post("/api/webhooks", json={
            "project": project, "url": f"{server.url}/labelstudio/webhook", "send_payload": True,
            "send_for_all_actions": True,
        })
        assert response.status_code == 201, response.text
    annotate(labelstudio, tasks[0], painted(surgery, 0), surgery.arms[0])
    time.sleep(1.0)
    with Client(server.url, surgery.token) as client:
        assert client.corrections.list(surgery.surgery_id) == []
    assert httpx.post(f"{server.url}/labelstudio/webhook", json={}).status_code == 401
