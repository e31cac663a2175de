"""`ssts-client labelstudio pull` against a real Label Studio 1.23 (tests/clients/labelstudio_server.py)
and the real server: masks pushed as predictions, fixed by a labeller through Label Studio's own
API (a brush annotation made from the prediction, some pixels changed), pulled back as the
surgery's corrections and read back pixel for pixel; Label Studio's and the server's refusals
in one line. And the loop the corrections are for: push, fix, pull, retrain, push again."""

from __future__ import annotations

import json
import uuid
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from label_studio_converter.brush import decode_rle, mask2rle
from numpy.typing import NDArray

from clients import Client
from clients.labelstudio import label_config, pull, push
from ssts_engine.io import decode_png
from ssts_engine.synth import SyntheticSurgeryFiles

from ..server.exports.conftest import build_mask, save_segmentation
from ..server.jobs.workers import PIPELINE
from .conftest import LiveServer
from .labelstudio_server import LabelStudioServer
from .test_cli import Cli, one_error_line

pytestmark = pytest.mark.slow  # needs the session's real Label Studio


@dataclass(frozen=True)
class Pushed:
    """A surgery of its own (video, a segmentation of frames 0-4 of its one arm) pushed into a
    Label Studio project of its own: one task per frame, each with our prediction."""

    token: str
    surgery_id: str
    project: int
    tasks: dict[int, dict[str, Any]]  # frame -> Label Studio's task
    height: int
    width: int


@pytest.fixture
def pushed(
    server: LiveServer, labelstudio: LabelStudioServer, synthetic: SyntheticSurgeryFiles, description: dict[str, Any]
) -> Pushed:
    token = server.token()
    arms = [str(arm["name"]) for arm in description["robot"]["arms"]]
    with Client(server.url, token) as client:
        surgery = client.surgeries.create(description)
        video = client.surgeries.upload_video(surgery.id, synthetic.video)
        height, width = int(video.info["height"]), int(video.info["width"])
        masks = {i: build_mask(i, height, width).astype(np.uint8) for i in range(5)}
        save_segmentation(server.runtime, surgery.id, masks, encoding="arms")
        project = labelstudio.create_project(label_config(arms), "pull")
        push(client, surgery.id, ls_url=labelstudio.url, ls_token=labelstudio.pat, project=project)
    tasks = {int(t["data"]["frame"]): t for t in labelstudio.tasks(project)}
    return Pushed(token, surgery.id, project, tasks, height, width)


@pytest.fixture
def cli(capsys: pytest.CaptureFixture[str], server: LiveServer, pushed: Pushed) -> Cli:
    return Cli(capsys, server.url, pushed.token)


def brush_mask(region: dict[str, Any]) -> NDArray[np.bool_]:
    """A brush region's mask, decoded by Label Studio's own converter (alpha painted)."""
    height, width = region["original_height"], region["original_width"]
    return np.asarray(decode_rle(region["value"]["rle"]).reshape(height, width, 4)[..., 3] > 0)


def fix(
    labelstudio: LabelStudioServer, task_id: int, change: Any, size: tuple[int, int] | None = None
) -> NDArray[np.bool_]:
    """What a labeller does: open the task, take the prediction, paint over it, submit. The
    annotation is the prediction's region (or, where the network saw no arm, a new region of
    arm `left` on a frame of `size`, height and width) with `change(mask)` as its brush; the
    mask returned."""
    (prediction,) = labelstudio.predictions(task_id)
    height, width = size or (0, 0)
    assert prediction["result"] or size, "an empty prediction: give the frame's size"
    regions = prediction["result"] or [{
        "from_name": "tool", "to_name": "image", "type": "brushlabels", "original_width": width,
        "original_height": height, "image_rotation": 0,
        "value": {"format": "rle", "rle": mask2rle(np.zeros((height, width), np.uint8)), "brushlabels": ["left"]},
    }]
    (region,) = regions
    mask = brush_mask(region)
    change(mask)
    rle = [int(v) for v in mask2rle(mask.astype(np.uint8) * 255)]
    annotation = {**region, "id": uuid.uuid4().hex[:10], "value": {**region["value"], "rle": rle}}
    with labelstudio.api() as api:
        response = api.post(f"/api/tasks/{task_id}/annotations", json={"result": [annotation]})
        assert response.status_code == 201, response.text
    assert np.array_equal(brush_mask(annotation), mask)  # what Label Studio will hold is what was painted
    return mask


def widen(mask: NDArray[np.bool_]) -> None:
    """A labeller's fix: paint a block the network missed, rub out what it saw at the top."""
    mask[400:440, 30:90] = True
    mask[: mask.shape[0] // 5, :] = False


def import_tasks(labelstudio: LabelStudioServer, project: int, tasks: list[dict[str, Any]]) -> None:
    with labelstudio.api() as api:
        response = api.post(f"/api/projects/{project}/import", json=tasks)
        assert response.status_code == 201, response.text


def test_a_labellers_brush_fix_is_stored_pixel_for_pixel(
    cli: Cli, labelstudio: LabelStudioServer, pushed: Pushed, server: LiveServer
) -> None:
    fixed = fix(labelstudio, pushed.tasks[2]["id"], widen)
    assert fixed.any() and not np.array_equal(fixed, build_mask(2, pushed.height, pushed.width))
    with labelstudio.api() as api:  # a labeller skips frame 4: a cancelled annotation, no correction
        skipped = api.post(
            f"/api/tasks/{pushed.tasks[4]['id']}/annotations", json={"result": [], "was_cancelled": True}
        )
        assert skipped.status_code == 201, skipped.text
    account = ("--ls-url", labelstudio.url, "--ls-token", labelstudio.pat, "--project", str(pushed.project))
    doc = cli.json("labelstudio", "pull", pushed.surgery_id, *account)
    assert (doc["project"], doc["tasks"], doc["sent"], doc["skipped"]) == (pushed.project, 2, 2, 0)
    (stored,) = doc["stored"]
    assert (stored["frame"], stored["version"]) == (2, 1)
    assert stored["source"] == f"labelstudio {labelstudio.url}/projects/{pushed.project}"
    assert [(a["name"], a["pixels"]) for a in stored["arms"]] == [("left", int(fixed.sum()))]
    with Client(server.url, pushed.token) as client:
        assert [c.frame for c in client.corrections.list(pushed.surgery_id)] == [2]
        assert np.array_equal(decode_png(client.corrections.mask(pushed.surgery_id, 2)), fixed.astype(np.uint8))
    # Pulled again (with the legacy token, as text), the same annotation is the frame's next version.
    status, out, err = cli("labelstudio", "pull", pushed.surgery_id, *account[:3], labelstudio.legacy_token,
                           "--project", str(pushed.project))
    assert status == 0 and out == ""
    project = pushed.project
    assert err.strip() == f"Label Studio project {project}: sent 2 annotated tasks; stored 1 correction (frame 2)"


def test_a_task_of_no_frame_of_the_video_is_the_servers_refusal(
    cli: Cli, labelstudio: LabelStudioServer, pushed: Pushed, server: LiveServer
) -> None:
    fix(labelstudio, pushed.tasks[1]["id"], widen)
    (prediction,) = labelstudio.predictions(pushed.tasks[1]["id"])
    beyond = {
        "data": {"image": f"{server.url}/v1/surgeries/{pushed.surgery_id}/frames/999.jpg", "frame": 999,
                 "surgery": pushed.surgery_id},
        "annotations": [{"result": prediction["result"]}],
    }
    import_tasks(labelstudio, pushed.project, [beyond])
    status, out, err = cli("labelstudio", "pull", pushed.surgery_id, "--ls-url", labelstudio.url,
                           "--ls-token", labelstudio.pat, "--project", str(pushed.project))
    assert status == 1 and out == ""
    line = one_error_line(err)
    assert f"1 entry of the labelstudio file matches no frame of surgery {pushed.surgery_id}" in line
    assert "(frame 999, outside the video's frames 0-29)" in line and "Nothing was stored" in line
    with Client(server.url, pushed.token) as client:
        assert client.corrections.list(pushed.surgery_id) == []  # frame 1's fix neither: the file goes whole


def test_tasks_of_other_surgeries_are_left_out(
    cli: Cli, labelstudio: LabelStudioServer, pushed: Pushed, server: LiveServer, description: dict[str, Any]
) -> None:
    fix(labelstudio, pushed.tasks[3]["id"], widen)
    (prediction,) = labelstudio.predictions(pushed.tasks[3]["id"])
    other = str(uuid.uuid4())
    elsewhere = {
        "data": {"image": f"{server.url}/v1/surgeries/{other}/frames/3.jpg", "frame": 3, "surgery": other},
        "annotations": [{"result": prediction["result"]}],
    }
    import_tasks(labelstudio, pushed.project, [elsewhere])
    account = ("--ls-url", labelstudio.url, "--ls-token", labelstudio.pat, "--project", str(pushed.project))
    status, _, err = cli("labelstudio", "pull", pushed.surgery_id, *account)
    assert status == 0
    assert "sent 1 annotated task (1 of other surgeries left out); stored 1 correction (frame 3)" in err
    # A surgery none of whose tasks the project holds: nothing is sent, and it says why.
    with Client(server.url, pushed.token) as client:
        third = client.surgeries.create(description).id
    status, _, err = cli("labelstudio", "pull", third, *account)
    assert status == 1
    line = one_error_line(err)
    assert f"Label Studio project {pushed.project}'s 2 annotated tasks are all of other surgeries" in line
    assert other in line and pushed.surgery_id in line and f"none of surgery {third}" in line


def test_label_studios_refusals_in_one_line(cli: Cli, labelstudio: LabelStudioServer, pushed: Pushed) -> None:
    base = ("labelstudio", "pull", pushed.surgery_id, "--ls-url", labelstudio.url)
    status, out, err = cli(*base, "--ls-token", labelstudio.pat, "--project", str(pushed.project))
    assert status == 0 and out == ""  # no annotation yet: nothing to send, which is no error
    assert f"Label Studio project {pushed.project} has no annotated task yet: nothing sent" in err
    status, _, err = cli(*base, "--ls-token", "0123456789abcdef0123456789abcdef01234567", "--project", "1")
    assert status == 1 and "answered 401 to GET" in one_error_line(err) and "Invalid token" in err
    status, _, err = cli(*base, "--ls-token", labelstudio.pat, "--project", "999999")
    assert status == 1 and "answered 404 to GET" in one_error_line(err) and "/api/projects/999999/export" in err
    status, _, err = cli("labelstudio", "pull", pushed.surgery_id, "--ls-url", "http://127.0.0.1:9",
                         "--ls-token", "key", "--project", "3")
    assert status == 1
    assert one_error_line(err).startswith("error: cannot reach Label Studio at http://127.0.0.1:9/api/projects/3/export")
    status, _, err = cli(*base, "--ls-token", labelstudio.pat, "--project", "3", "--labels", "Grasper")
    assert status == 2 and "--labels" in one_error_line(err)


def test_a_teams_own_project_with_a_labels_mapping(
    server: LiveServer, labelstudio: LabelStudioServer, pushed: Pushed
) -> None:
    """Tasks of the team's own images (their file names give the frames) and a label of the
    team's own name, mapped to the arm."""
    config = (
        '<View><Image name="frame" value="$img"/><BrushLabels name="instruments" toName="frame">'
        '<Label value="Needle driver" background="#ff0000"/></BrushLabels></View>'
    )
    project = labelstudio.create_project(config, "a team's own")
    (prediction,) = labelstudio.predictions(pushed.tasks[0]["id"])
    (region,) = prediction["result"]
    painted = {**region, "from_name": "instruments", "to_name": "frame",
               "value": {**region["value"], "brushlabels": ["Needle driver"]}}
    import_tasks(labelstudio, project, [
        {"data": {"img": "https://files.example/op7/frame_000000.jpg"}, "annotations": [{"result": [painted]}]}
    ])
    with Client(server.url, pushed.token) as client:
        result = pull(client, pushed.surgery_id, ls_url=labelstudio.url, ls_token=labelstudio.legacy_token,
                      project=project, labels={"Needle driver": "left"})
        mask = decode_png(client.corrections.mask(pushed.surgery_id, 0))
    assert result.corrections is not None and [c.frame for c in result.corrections.stored] == [0]
    assert np.array_equal(mask, brush_mask(region).astype(np.uint8))


def test_push_fix_pull_retrain_push_again(
    server: LiveServer,
    labelstudio: LabelStudioServer,
    synthetic: SyntheticSurgeryFiles,
    description: dict[str, Any],
    capsys: pytest.CaptureFixture[str],
) -> None:
    """The loop, as docs/client.md tells it: a pipeline's masks pushed as predictions, one fixed
    by a labeller, pulled back (queueing a retrain at auto_retrain_after), a retrain on it, and the
    newer masks pushed again: the predictions replaced, the labeller's annotation kept."""
    token = server.token()
    cli = Cli(capsys, server.url, token)
    status, out, _ = cli("surgeries", "create", str(synthetic.surgery))
    sid = out.strip()
    assert cli("upload-video", sid, str(synthetic.video))[0] == 0
    assert cli("upload-joints", sid, str(synthetic.joints))[0] == 0
    done = cli.json("jobs", "create", sid, "pipeline", "--params", json.dumps(PIPELINE), "--wait", "--timeout", "240")
    assert done["status"] == "succeeded"
    account = ("--ls-url", labelstudio.url, "--ls-token", labelstudio.pat)
    status, out, _ = cli("labelstudio", "create-project", sid, *account)
    project = out.strip()
    first = cli.json("labelstudio", "push", sid, *account, "--project", project)
    assert first["created"] == 5
    tasks = {int(t["data"]["frame"]): t for t in labelstudio.tasks(int(project))}
    (before,) = labelstudio.predictions(tasks[2]["id"])
    assert before["model_version"] == "ssts-segmentation-v1"

    video = cli.json("surgeries", "get", sid)["video"]["info"]
    size = (int(video["height"]), int(video["width"]))
    fixed = fix(labelstudio, tasks[2]["id"], widen, size)  # the tiny pipeline's network may see nothing there
    assert fixed.any()
    assert cli.json("surgeries", "set", sid, "--auto-retrain-after", "1")["auto_retrain_after"] == 1
    status, _, err = cli("labelstudio", "pull", sid, *account, "--project", project)
    assert status == 0 and "stored 1 correction (frame 2); queued retrain job " in err
    queued = err.strip().rsplit(" ", 1)[-1]
    # The queued retrain trains with the defaults (minutes here): this test runs a tiny one instead.
    cli.json("jobs", "cancel", queued)
    retrain = {"train": {"epochs": 1, "grabcut_labels": False}, "segment": {"frames": "0-4"}}
    # Each wait is bounded well inside the test's timeout, so a stall names the job it is in.
    job = cli.json("jobs", "create", sid, "retrain", "--params", json.dumps(retrain), "--wait", "--no-progress",
                   "--timeout", "240")
    assert job["status"] == "succeeded" and job["result"]["segmentation_id"]
    assert job["result"]["corrections_used"] == 1  # the labeller's frame 2
    assert cli.json("jobs", "get", queued)["status"] == "cancelled"

    again = cli.json("labelstudio", "push", sid, *account, "--project", project)
    assert (again["created"], again["updated"]) == (0, 5)
    (after,) = labelstudio.predictions(tasks[2]["id"])
    assert after["model_version"] == "ssts-segmentation-v2"
    with labelstudio.api() as api:
        (kept,) = api.get(f"/api/tasks/{tasks[2]['id']}/annotations").json()
    assert np.array_equal(brush_mask(kept["result"][0]), fixed)  # the labeller's work stays beside the new masks
