"""The job routes without workers: what is accepted (202, queued), refused (409, 422), cancelled, and
who may see it. Jobs stay queued here: the session's app runs no worker."""

from __future__ import annotations

from typing import Any

import pytest

from server.runtime import Runtime

from ..helpers import assert_problem
from ..testclient import TestClient

SOME_ID = "00000000-0000-4000-8000-000000000000"
Headers = dict[str, str]


def post_job(client: TestClient, surgery_id: str, headers: Headers, kind: str, **params: Any) -> Any:
    return client.post(f"/v1/surgeries/{surgery_id}/jobs", json={"kind": kind, "params": params}, headers=headers)


def test_a_calibrate_job_is_queued_with_its_params(
    client: TestClient, auth: Headers, uploaded: str, runtime: Runtime
) -> None:
    before = runtime.queue.pending()
    response = post_job(client, uploaded, auth, "calibrate", frames="0-4", iterations=3)
    assert response.status_code == 202, response.text
    job = response.json()
    assert job["status"] == "queued" and job["progress"] == 0 and job["kind"] == "calibrate"
    assert job["params"] == {"frames": "0-4", "iterations": 3, "seed": 0, "method": "robust", "refine": True,
                             "use_corrections": True}
    assert job["error"] is None and job["result"] is None and job["attempts"] == 0
    assert runtime.queue.pending() == before + 1  # enqueued once the job was committed
    assert client.get(f"/v1/jobs/{job['id']}", headers=auth).json() == job
    listed = client.get(f"/v1/surgeries/{uploaded}/jobs", headers=auth).json()
    assert listed["total"] == 1 and [j["id"] for j in listed["items"]] == [job["id"]]


def test_frames_as_a_list(client: TestClient, auth: Headers, uploaded: str) -> None:
    response = post_job(client, uploaded, auth, "calibrate", frames=[0, 7, 14])
    assert response.status_code == 202, response.text
    assert response.json()["params"]["frames"] == [0, 7, 14]


def test_calibrate_before_uploads_is_409_naming_them(
    client: TestClient, auth: Headers, surgery_id: str, runtime: Runtime
) -> None:
    before = runtime.queue.pending()
    response = post_job(client, surgery_id, auth, "calibrate")
    put_video = f"PUT /v1/surgeries/{surgery_id}/video"
    assert_problem(response, 409, "job-input-missing", "a video and a joint log", put_video)
    assert_problem(post_job(client, surgery_id, auth, "pipeline"), 409, "job-input-missing", "joint log")
    assert runtime.queue.pending() == before  # nothing enqueued for a refused job
    assert client.get(f"/v1/surgeries/{surgery_id}/jobs", headers=auth).json()["total"] == 0


def test_train_before_any_calibration_is_409(client: TestClient, auth: Headers, uploaded: str) -> None:
    response = post_job(client, uploaded, auth, "train", epochs=1)
    assert_problem(response, 409, "job-input-missing", "needs a calibration", "run a calibrate job first")


def test_segment_before_any_model_is_409(client: TestClient, auth: Headers, uploaded: str) -> None:
    response = post_job(client, uploaded, auth, "segment")
    assert_problem(response, 409, "job-input-missing", "trained model", "run a train job first")


def test_train_with_an_unknown_calibration_is_404(client: TestClient, auth: Headers, uploaded: str) -> None:
    response = post_job(client, uploaded, auth, "train", calibration_id=SOME_ID)
    assert_problem(response, 404, "calibration-not-found", SOME_ID)


@pytest.mark.parametrize(
    ("kind", "params", "field", "fragment"),
    [
        ("calibrate", {"iterations": 0}, "params.iterations", "greater than or equal to 1"),
        ("calibrate", {"frames": "5-2"}, "params.frames", "runs backwards"),
        ("calibrate", {"frames": "0-99"}, "params.frames", "outside the video's 0-29"),
        ("calibrate", {"frames": "a-b"}, "params.frames", "not an index or an a-b range"),
        ("calibrate", {"frames": []}, "params.frames", "at least one frame"),
        ("calibrate", {"method": "magic"}, "params.method", "'robust' or 'paper'"),
        ("calibrate", {"iterations": 2, "speed": "max"}, "params.speed", "Extra inputs are not permitted"),
        ("train", {"profile": "slow"}, "params.profile", "'fast' or 'paper'"),
        ("train", {"epochs": -1}, "params.epochs", "greater than or equal to 1"),
        ("train", {"grabcut_labels": "perhaps"}, "params.grabcut_labels", "valid boolean"),
        ("segment", {"mixed_precision": "fast"}, "params.mixed_precision", "valid boolean"),
        ("segment", {"crf": "sometimes"}, "params.crf", "valid boolean"),
        ("segment", {"threshold": 1.0}, "params.threshold", "less than 1"),
        ("segment", {"threshold": 0}, "params.threshold", "greater than 0"),
        ("segment", {"only_arm_regions": "maybe"}, "params.only_arm_regions", "valid boolean"),
        ("segment", {"frames": [0, -1]}, "params.frames", "0-based indices, got -1"),
        ("segment", {"frames": 7}, "params.frames", "a list of 0-based frame indices or a string"),
        ("pipeline", {"train": {"calibration_id": SOME_ID}}, "params.train", "its own calibration"),
        ("pipeline", {"segment": {"frames": "0-30"}}, "params.segment.frames", "outside the video"),
        # Bounds are checked before a range is listed: this one would be 22 GB of frame numbers.
        ("calibrate", {"frames": "0-999999999"}, "params.frames", "outside the video's 0-29"),
        ("calibrate", {"frames": "\u00b2"}, "params.frames", "not an index or an a-b range"),
        ("calibrate", {"frames": "9" * 5000}, "params.frames", "past the largest frame index"),
        ("calibrate", {"frames": "0," * 100_000}, "params.frames", "more than 100000 parts"),
        ("calibrate", {"frames": list(range(100_001))}, "params.frames", "at most 100000 indices, got 100001"),
        ("segment", {"frames": [0, 2**31]}, "params.frames", "below 2147483648, got 2147483648"),
        ("segment", {"frames": [0, 30]}, "params.frames", "frames 30 is outside the video's 0-29"),
        ("segment", {"frames": ["a"]}, "params.frames", "valid integer"),
        ("calibrate", {"seed": 2**64}, "params.seed", "less than 18446744073709551616"),
        ("train", {"seed": -1}, "params.seed", "greater than or equal to 0"),
        ("pipeline", {"calibrate": {"frames": [-1]}}, "params.calibrate.frames", "0-based indices, got -1"),
    ],
)
def test_bad_params_are_422_naming_the_field(
    client: TestClient, auth: Headers, uploaded: str, kind: str, params: dict[str, Any], field: str, fragment: str
) -> None:
    body = assert_problem(post_job(client, uploaded, auth, kind, **params), 422, "job-params-invalid", fragment)
    assert field in [e["field"] for e in body["errors"]], body
    assert field in body["detail"]
    assert client.get(f"/v1/surgeries/{uploaded}/jobs", headers=auth).json()["total"] == 0


def test_the_largest_seed_and_list_are_accepted(client: TestClient, auth: Headers, uploaded: str) -> None:
    frames = [i % 30 for i in range(100_000)]
    response = post_job(client, uploaded, auth, "calibrate", frames=frames, seed=2**64 - 1)
    assert response.status_code == 202, response.text
    assert response.json()["params"]["seed"] == 2**64 - 1


def test_openapi_shows_each_kind_s_params_with_their_bounds(client: TestClient) -> None:
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    refs = [item["$ref"].rsplit("/", 1)[-1] for item in schemas["JobCreate"]["properties"]["params"]["anyOf"]]
    assert refs == ["CalibrateParams", "TrainParams", "SegmentParams", "PipelineParams", "RetrainParams"]
    calibrate = schemas["CalibrateParams"]["properties"]
    as_list, as_text = calibrate["frames"]["anyOf"][0]["oneOf"]
    assert (as_list["minItems"], as_list["maxItems"]) == (1, 100_000)
    assert (as_list["items"]["minimum"], as_list["items"]["exclusiveMaximum"]) == (0, 2**31)
    assert as_text["maxLength"] == 2_500_000
    assert (calibrate["iterations"]["anyOf"][0]["maximum"], calibrate["seed"]["exclusiveMaximum"]) == (1e6, 2**64)
    assert schemas["TrainParams"]["properties"]["epochs"]["anyOf"][0]["maximum"] == 100_000


def test_an_unknown_kind_is_422(client: TestClient, auth: Headers, uploaded: str) -> None:
    response = client.post(f"/v1/surgeries/{uploaded}/jobs", json={"kind": "dance"}, headers=auth)
    body = assert_problem(response, 422, "invalid-request", "body.kind")
    assert body["errors"][0]["field"] == "body.kind"


def test_a_queued_job_cancelled_never_starts(client: TestClient, auth: Headers, uploaded: str) -> None:
    job = post_job(client, uploaded, auth, "calibrate").json()
    cancelled = client.post(f"/v1/jobs/{job['id']}/cancel", headers=auth)
    assert cancelled.status_code == 200, cancelled.text
    body = cancelled.json()
    assert body["status"] == "cancelled" and body["cancel_requested"] and body["finished_at"]
    assert body["started_at"] is None and body["attempts"] == 0
    again = client.post(f"/v1/jobs/{job['id']}/cancel", headers=auth)
    assert_problem(again, 409, "job-already-finished", "cancelled")


def test_another_organisation_sees_no_job(
    client: TestClient, auth: Headers, other_auth: Headers, uploaded: str
) -> None:
    job = post_job(client, uploaded, auth, "calibrate").json()
    assert_problem(client.get(f"/v1/jobs/{job['id']}", headers=other_auth), 404, "job-not-found", job["id"])
    assert_problem(client.post(f"/v1/jobs/{job['id']}/cancel", headers=other_auth), 404, "job-not-found")
    for path in ("jobs", "calibration", "models", "segmentations"):
        response = client.get(f"/v1/surgeries/{uploaded}/{path}", headers=other_auth)
        assert_problem(response, 404, "surgery-not-found")
    assert_problem(post_job(client, uploaded, other_auth, "calibrate"), 404, "surgery-not-found")
    # ... and the job is untouched for its own organisation.
    assert client.get(f"/v1/jobs/{job['id']}", headers=auth).json()["status"] == "queued"


def test_no_such_job_is_404(client: TestClient, auth: Headers) -> None:
    assert_problem(client.get(f"/v1/jobs/{SOME_ID}", headers=auth), 404, "job-not-found")


def test_results_are_empty_before_any_job(client: TestClient, auth: Headers, uploaded: str) -> None:
    assert client.get(f"/v1/surgeries/{uploaded}/calibration", headers=auth).json() == {"latest": None, "items": []}
    assert client.get(f"/v1/surgeries/{uploaded}/models", headers=auth).json() == {"items": []}
    assert client.get(f"/v1/surgeries/{uploaded}/segmentations", headers=auth).json() == {"items": []}
    response = client.get(f"/v1/surgeries/{uploaded}/models/{SOME_ID}/checkpoint", headers=auth)
    assert_problem(response, 404, "model-not-found")


def test_deleting_the_surgery_deletes_its_jobs(client: TestClient, auth: Headers, uploaded: str) -> None:
    job = post_job(client, uploaded, auth, "calibrate").json()
    assert client.delete(f"/v1/surgeries/{uploaded}", headers=auth).status_code == 204
    assert_problem(client.get(f"/v1/jobs/{job['id']}", headers=auth), 404, "job-not-found")
