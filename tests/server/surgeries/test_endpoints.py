"""Create, read, list and delete surgeries through HTTP."""

import copy
import datetime as dt
from typing import Any

import pytest

from server.runtime import Runtime
from server.storage import LocalStorage

from ..helpers import Inputs, assert_problem, stored_files, upload_count
from ..testclient import TestClient


def test_create_then_get(client: TestClient, auth: dict[str, str], description: dict[str, Any]) -> None:
    created = client.post("/v1/surgeries", json=description, headers=auth)
    assert created.status_code == 201
    body = created.json()
    assert body["name"] == description["name"]
    got = client.get(f"/v1/surgeries/{body['id']}", headers=auth)
    assert got.status_code == 200
    surgery = got.json()
    assert surgery["id"] == body["id"]
    assert surgery["description"] == description  # as posted
    assert surgery["video"] is None and surgery["joints"] is None
    created_at = dt.datetime.fromisoformat(surgery["created_at"])
    assert created_at.tzinfo is not None
    assert abs((dt.datetime.now(dt.UTC) - created_at).total_seconds()) < 60


def _broken(description: dict[str, Any], path: list[Any], value: Any = None, delete: bool = False) -> dict[str, Any]:
    doc = copy.deepcopy(description)
    target = doc
    for key in path[:-1]:
        target = target[key]
    if delete:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return doc


@pytest.mark.parametrize(
    ("path", "value", "delete", "field", "says"),
    [
        (["camera", "fx"], None, True, "camera.fx", "required field is missing"),
        (["camera", "fx"], "560", False, "camera.fx", "expected a number"),
        (["camera", "k1"], 0.1, False, "camera.k1", "unknown field"),
        (["robot", "arms"], [], False, "robot.arms", "at least one arm"),
        (["hand_eye_guess", 3], [0, 0, 1, 1], False, "hand_eye_guess[3]", "last row must be [0, 0, 0, 1]"),
        (["robot", "arms", 0, "units"], {"length": "cm"}, False, "robot.arms[0].units.length", "'mm' or 'm'"),
        # Numbers past the format's limits (docs/surgery-format.md, "Limits").
        (["camera", "width"], 10**12, False, "camera.width", "must be at most 8192 pixels"),
        (["camera", "fy"], 1e9, False, "camera.fy", "must be at most"),
        (["camera", "distortion"], [1e6, 0, 0, 0, 0], False, "camera.distortion[0]", "k1 must lie in [-100, 100]"),
        (["robot", "arms", 0, "diameter_mm"], 1e7, False, "robot.arms[0].diameter_mm", "at most 100 mm"),
        (["robot", "arms", 0, "base_pose", 2, 3], 1e9, False, "robot.arms[0].base_pose[2][3]", "at most 10000 mm"),
        (["search_bounds", "translation_mm"], 1e5, False, "search_bounds.translation_mm", "at most 1000 mm"),
    ],
)
def test_invalid_description_names_the_field(
    client: TestClient,
    auth: dict[str, str],
    description: dict[str, Any],
    path: list[Any],
    value: Any,
    delete: bool,
    field: str,
    says: str,
) -> None:
    response = client.post("/v1/surgeries", json=_broken(description, path, value, delete), headers=auth)
    body = assert_problem(response, 422, "surgery-description-invalid", f"{field}: ", says, "docs/surgery-format.md")
    assert body["field"] == field
    assert client.get("/v1/surgeries", headers=auth).json()["total"] == 0


@pytest.mark.parametrize(
    ("body", "says"),
    [(b"[1, 2]", "$: expected an object, got a list"), (b"{name: 1}", "$: not valid JSON"), (b"", "$: not valid JSON")],
)
def test_description_must_be_a_json_object(client: TestClient, auth: dict[str, str], body: bytes, says: str) -> None:
    response = client.post("/v1/surgeries", content=body, headers={**auth, "content-type": "application/json"})
    assert assert_problem(response, 422, "surgery-description-invalid", says)["field"] == "$"


def test_name_too_long(client: TestClient, auth: dict[str, str], description: dict[str, Any]) -> None:
    response = client.post("/v1/surgeries", json={**description, "name": "n" * 201}, headers=auth)
    assert assert_problem(response, 422, "surgery-description-invalid", "at most 200 characters")["field"] == "name"


def test_huge_description_is_refused(client: TestClient, auth: dict[str, str], description: dict[str, Any]) -> None:
    doc = {**description, "name": "x" * (2 * 1024 * 1024)}
    assert_problem(client.post("/v1/surgeries", json=doc, headers=auth), 413, "request-too-large", "1048576 bytes")


def test_list_pages_newest_first(client: TestClient, auth: dict[str, str], description: dict[str, Any]) -> None:
    ids = []
    for i in range(3):
        response = client.post("/v1/surgeries", json={**description, "name": f"s{i}"}, headers=auth)
        ids.append(response.json()["id"])
    first = client.get("/v1/surgeries?limit=2", headers=auth).json()
    assert (first["total"], first["limit"], first["offset"]) == (3, 2, 0)
    second = client.get("/v1/surgeries?limit=2&offset=2", headers=auth).json()
    assert second["total"] == 3
    names = [s["name"] for s in first["items"] + second["items"]]
    assert names == ["s2", "s1", "s0"]
    assert {s["id"] for s in first["items"] + second["items"]} == set(ids)
    assert client.get("/v1/surgeries?offset=10", headers=auth).json()["items"] == []


@pytest.mark.parametrize("query", ["limit=0", "limit=101", "offset=-1", "limit=abc"])
def test_list_refuses_bad_paging(client: TestClient, auth: dict[str, str], query: str) -> None:
    assert_problem(client.get(f"/v1/surgeries?{query}", headers=auth), 422, "invalid-request", query.split("=")[0])


def test_get_unknown_surgery(client: TestClient, auth: dict[str, str]) -> None:
    missing = "11111111-1111-4111-8111-111111111111"
    assert_problem(client.get(f"/v1/surgeries/{missing}", headers=auth), 404, "surgery-not-found", missing)


def test_delete_removes_rows_and_files(
    client: TestClient, runtime: Runtime, storage: LocalStorage, auth: dict[str, str], surgery_id: str, inputs: Inputs
) -> None:
    assert client.put(f"/v1/surgeries/{surgery_id}/video", content=inputs.video, headers=auth).status_code == 200
    assert client.put(f"/v1/surgeries/{surgery_id}/joints", content=inputs.joints, headers=auth).status_code == 200
    assert len(stored_files(storage)) == 3  # video, its timestamps, joint log
    assert client.delete(f"/v1/surgeries/{surgery_id}", headers=auth).status_code == 204
    assert upload_count(runtime) == 0
    assert stored_files(storage) == []
    assert_problem(client.get(f"/v1/surgeries/{surgery_id}", headers=auth), 404, "surgery-not-found")
    assert_problem(client.delete(f"/v1/surgeries/{surgery_id}", headers=auth), 404, "surgery-not-found")
    assert client.get("/v1/surgeries", headers=auth).json()["total"] == 0


def test_delete_keeps_files_another_surgery_shares(
    client: TestClient,
    storage: LocalStorage,
    auth: dict[str, str],
    other_auth: dict[str, str],
    description: dict[str, Any],
    inputs: Inputs,
) -> None:
    mine = client.post("/v1/surgeries", json=description, headers=auth).json()["id"]
    theirs = client.post("/v1/surgeries", json=description, headers=other_auth).json()["id"]
    for sid, headers in ((mine, auth), (theirs, other_auth)):
        assert client.put(f"/v1/surgeries/{sid}/video", content=inputs.video, headers=headers).status_code == 200
    shared = stored_files(storage)
    assert len(shared) == 2  # the same bytes are stored once
    assert client.delete(f"/v1/surgeries/{mine}", headers=auth).status_code == 204
    assert stored_files(storage) == shared
    video = client.get(f"/v1/surgeries/{theirs}", headers=other_auth).json()["video"]
    assert storage.exists(f"sha256/{video['sha256'][:2]}/{video['sha256'][2:]}")
    assert client.delete(f"/v1/surgeries/{theirs}", headers=other_auth).status_code == 204
    assert stored_files(storage) == []
