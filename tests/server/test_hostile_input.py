"""Input that Python, the database or the framework cannot take gets a 4xx problem naming what is
wrong, the same on SQLite and PostgreSQL; never a 500, and nothing is stored."""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import pytest

from server.app import create_app
from server.config import Settings

from .helpers import assert_problem
from .testclient import TestClient

Headers = dict[str, str]
JSON = {"Content-Type": "application/json"}
BIG_INT = "1" * 5000  # past Python's int_max_str_digits (4300)
DEEP = "[" * 100_000 + "]" * 100_000  # past Python's recursion limit


def _with_arm_name(description: dict[str, Any], name: str) -> dict[str, Any]:
    arms = [{**description["robot"]["arms"][0], "name": name}]
    return {**description, "robot": {**description["robot"], "arms": arms}}


def _surgery_count(client: TestClient, auth: Headers) -> int:
    total: int = client.get("/v1/surgeries", headers=auth).json()["total"]
    return total


@pytest.mark.parametrize(
    ("text", "field", "fragment"),
    [
        pytest.param(lambda d: json.dumps(d)[:-1] + f', "x": {BIG_INT}}}', "$", "more digits", id="5000-digit-int"),
        pytest.param(lambda d: DEEP, "$", "nested too deep", id="deep-nesting"),
        pytest.param(lambda d: json.dumps(d).replace('"name": "', '"name": "\xff', 1), "$", "not UTF-8",
                     id="invalid-utf-8"),
        pytest.param(lambda d: json.dumps({**d, "name": "a\ud800b"}), "name", "lone UTF-16 surrogate (\\ud800)",
                     id="lone-surrogate"),
        pytest.param(lambda d: json.dumps({**d, "name": "a\x00b"}), "name", "NUL character", id="nul-in-name"),
        pytest.param(lambda d: json.dumps(_with_arm_name(d, "left\x00")), "robot.arms[0].name", "NUL character",
                     id="nul-in-arm-name"),
        pytest.param(lambda d: json.dumps({**d, "\x00": 1}), "\x00", "its name holds a NUL", id="nul-in-key"),
    ],
)
def test_a_description_python_or_the_database_cannot_take_is_a_422(
    client: TestClient, auth: Headers, description: dict[str, Any], text: Any, field: str, fragment: str
) -> None:
    body = text(description).encode("utf-8", "surrogatepass").replace(b"\xc3\xbf", b"\xff")
    response = client.post("/v1/surgeries", content=body, headers={**auth, **JSON})
    problem = assert_problem(response, 422, "surgery-description-invalid", fragment)
    assert problem["field"] == field
    assert _surgery_count(client, auth) == 0


@pytest.mark.parametrize(
    ("body", "fragment"),
    [
        pytest.param(f'{{"kind": "calibrate", "params": {{"iterations": {BIG_INT}}}}}'.encode(), "more digits",
                     id="5000-digit-int"),
        pytest.param(DEEP.encode(), "nested too deep", id="deep-nesting"),
        pytest.param(b'{"kind": "calibrate\xff"}', "not UTF-8", id="invalid-utf-8"),
    ],
)
def test_a_json_body_python_cannot_parse_is_a_422_like_invalid_json(
    client: TestClient, auth: Headers, surgery_id: str, body: bytes, fragment: str
) -> None:
    response = client.post(f"/v1/surgeries/{surgery_id}/jobs", content=body, headers={**auth, **JSON})
    problem = assert_problem(response, 422, "invalid-request", "body: ", fragment)
    assert problem["errors"][0]["type"] == "json_invalid"


@pytest.mark.parametrize(
    ("path", "document", "field"),
    [
        ("/v1/surgeries/{id}/jobs", {"kind": "calibrate", "params": {"frames": "1-3\x00"}}, "body.params.frames"),
        ("/v1/surgeries/{id}/jobs", {"kind": "calibrate", "params": {"x\ud800": 1}}, "body.params.x\ud800"),
        ("/labelstudio/setup", {"project": "1.1", "extra_params": {"surgery": "\x00"}}, "body.extra_params.surgery"),
        ("/labelstudio/predict", {"tasks": [{"data": {"image": "a\ud800"}}]}, "body.tasks[0].data.image"),
        ("/labelstudio/predict", {"tasks": [], "label_config": "<View>\x00</View>"}, "body.label_config"),
    ],
)
def test_text_that_cannot_be_stored_is_refused_in_every_json_body(
    client: TestClient, auth: Headers, surgery_id: str, path: str, document: dict[str, Any], field: str
) -> None:
    body = json.dumps(document).encode()  # \u0000 and \ud800 as JSON escapes, as a client sends them
    response = client.post(path.format(id=surgery_id), content=body, headers={**auth, **JSON})
    problem = assert_problem(response, 422, "invalid-request", field)
    assert problem["errors"][0]["field"] == field
    assert client.get(f"/v1/surgeries/{surgery_id}/jobs", headers=auth).json()["total"] == 0


def test_json_nested_past_the_limit_is_refused(client: TestClient, auth: Headers, surgery_id: str) -> None:
    nested: Any = 1
    for _ in range(70):
        nested = [nested]
    body = json.dumps({"kind": "calibrate", "params": {"x": nested}}).encode()
    response = client.post(f"/v1/surgeries/{surgery_id}/jobs", content=body, headers={**auth, **JSON})
    assert_problem(response, 422, "invalid-request", "nested deeper than 64 levels")


@pytest.mark.parametrize("path", ["/v1/surgeries", "/v1/surgeries/{id}/jobs"])
@pytest.mark.parametrize("parameter", ["offset", "limit"])
def test_paging_past_the_databases_integers_is_a_422(
    client: TestClient, auth: Headers, surgery_id: str, path: str, parameter: str
) -> None:
    response = client.get(path.format(id=surgery_id), params={parameter: 2**63}, headers=auth)
    assert_problem(response, 422, "invalid-request", f"query.{parameter}", "less than or equal")
    largest = client.get(path.format(id=surgery_id), params={"offset": 1_000_000_000}, headers=auth)
    assert largest.status_code == 200 and largest.json()["items"] == []


def test_openapi_shows_the_paging_bounds(client: TestClient) -> None:
    paths = client.get("/openapi.json").json()["paths"]
    for path in ("/v1/surgeries", "/v1/surgeries/{surgery_id}/jobs"):
        parameters = {p["name"]: p["schema"] for p in paths[path]["get"]["parameters"] if p["in"] == "query"}
        assert parameters["offset"]["maximum"] == 1_000_000_000
        assert parameters["limit"]["maximum"] == 100


def test_an_upload_keeps_only_printable_content_types(
    client: TestClient, auth: Headers, surgery_id: str, inputs: Any
) -> None:
    files = {"file": ("joints.csv", inputs.joints, "text/csv\x01\x7f")}
    response = client.put(f"/v1/surgeries/{surgery_id}/joints", files=files, headers=auth)
    assert response.status_code == 200, response.text
    assert response.json()["content_type"] == "text/csv"


class TestBodyLimits:
    """FastAPI's body limit, per route: cut as the body is read, answered as a problem naming the limit."""

    @pytest.fixture
    def small(self, settings: Settings, client: TestClient) -> Iterator[TestClient]:
        limited = settings.model_copy(
            update={"migrate_on_startup": False, "max_body_bytes": 10_000, "max_labelstudio_body_bytes": 50_000}
        )
        with TestClient(create_app(limited)) as small_client:
            yield small_client

    def test_a_declared_length_over_the_limit(self, small: TestClient, auth: Headers, surgery_id: str) -> None:
        body = b'{"kind": "calibrate", "params": {"frames": "' + b"1," * 10_000 + b'1"}}'
        response = small.post(f"/v1/surgeries/{surgery_id}/jobs", content=body, headers={**auth, **JSON})
        problem = assert_problem(response, 413, "request-too-large", "limit of 10000 bytes (SSTS_MAX_BODY_BYTES)")
        assert problem["limit_bytes"] == 10_000
        assert response.headers["connection"] == "close"

    def test_a_description_has_its_own_smaller_limit(self, client: TestClient, auth: Headers) -> None:
        body = b'{"name": "' + b"x" * (2 * 1024 * 1024) + b'"}'
        response = client.post("/v1/surgeries", content=body, headers={**auth, **JSON})
        assert_problem(response, 413, "request-too-large", "limit of 1048576 bytes")

    def test_the_largest_frame_selection_fits_the_default_limit(
        self, client: TestClient, auth: Headers, surgery_id: str
    ) -> None:
        # 100,000 parts (MAX_SELECTION_PARTS), each a 10-digit index: the largest params a job takes.
        frames = ",".join(str(2**31 - 1 - i) for i in range(100_000))
        body = json.dumps({"kind": "calibrate", "params": {"frames": frames}}).encode()
        assert len(body) > 1024 * 1024
        response = client.post(f"/v1/surgeries/{surgery_id}/jobs", content=body, headers={**auth, **JSON})
        assert response.status_code not in (413, 500), response.text[:300]

    def test_a_route_without_a_body_refuses_one_over_the_limit(self, small: TestClient, auth: Headers) -> None:
        response = small.request("GET", "/v1/surgeries", content=b"x" * 20_000, headers=auth)
        assert_problem(response, 413, "request-too-large", "limit of 10000 bytes")
        assert response.headers["connection"] == "close"

    def test_label_studio_bodies_have_their_own_limit(self, small: TestClient, auth: Headers) -> None:
        tasks = [{"id": i, "data": {"image": f"/frame_{i:06d}.jpg"}, "annotations": [], "predictions": []}
                 for i in range(300)]  # about 20 kB: over the JSON limit, under Label Studio's
        response = small.post("/labelstudio/predict", json={"tasks": tasks}, headers=auth)
        assert response.status_code == 200, response.text
        assert len(response.json()["results"]) == 300
        too_many = small.post("/labelstudio/predict", json={"tasks": tasks * 4}, headers=auth)
        assert_problem(too_many, 413, "request-too-large", "limit of 50000 bytes (SSTS_MAX_LABELSTUDIO_BODY_BYTES)")

    def test_uploads_keep_their_own_limits(self, small: TestClient, auth: Headers, surgery_id: str,
                                           inputs: Any) -> None:
        response = small.put(f"/v1/surgeries/{surgery_id}/video", content=inputs.video, headers=auth)
        assert response.status_code == 200, response.text  # 0.8 MB, far over the JSON bodies' 10 kB
