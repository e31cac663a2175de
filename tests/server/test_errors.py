"""Every error is problem+json, FastAPI's and Starlette's own included, and OpenAPI lists each route's errors."""

from pathlib import Path
from typing import Any

from server.app import create_app
from server.config import Settings

from .helpers import PROBLEM_JSON, assert_problem
from .testclient import TestClient


def test_unknown_route_is_a_problem(client: TestClient, auth: dict[str, str]) -> None:
    assert_problem(client.get("/v1/nothing", headers=auth), 404, "not-found", "/v1/nothing", "/openapi.json")


def test_wrong_method_names_the_allowed_ones(client: TestClient, auth: dict[str, str], surgery_id: str) -> None:
    response = client.put(f"/v1/surgeries/{surgery_id}", headers=auth)
    assert_problem(response, 405, "method-not-allowed", "PUT is not allowed", "DELETE, GET, PATCH")
    assert response.headers["allow"] == "DELETE, GET, PATCH"


def test_bad_query_parameter_names_the_parameter(client: TestClient, auth: dict[str, str]) -> None:
    body = assert_problem(client.get("/v1/surgeries?limit=0", headers=auth), 422, "invalid-request", "query.limit")
    assert body["errors"][0]["field"] == "query.limit"


def test_bad_path_parameter_names_the_parameter(client: TestClient, auth: dict[str, str]) -> None:
    assert_problem(client.get("/v1/surgeries/42", headers=auth), 422, "invalid-request", "path.surgery_id", "UUID")


def test_openapi_lists_the_errors_of_every_route(client: TestClient) -> None:
    schema = client.get("/openapi.json").json()
    assert "Problem" in schema["components"]["schemas"]
    operations: dict[tuple[str, str], dict[str, Any]] = {
        (method, path): op for path, item in schema["paths"].items() for method, op in item.items()
    }
    for (method, path), op in operations.items():
        errors = {code: r for code, r in op["responses"].items() if int(code) >= 400}
        for response in errors.values():
            assert list(response["content"]) == [PROBLEM_JSON], (method, path)
            assert response["content"][PROBLEM_JSON]["schema"] == {"$ref": "#/components/schemas/Problem"}
        if path.startswith("/v1/"):
            assert {"401", "422"} <= set(errors), (method, path)
            assert op["security"] == [{"HTTPBearer": []}]
    video = operations[("put", "/v1/surgeries/{surgery_id}/video")]["responses"]
    assert {"404", "409", "413", "422"} <= set(video)
    assert "/problems/video-unreadable" in video["422"]["description"]
    assert "/problems/video-camera-mismatch" in video["422"]["description"]
    assert "/problems/readyz" not in str(operations[("get", "/readyz")])
    assert "503" in operations[("get", "/readyz")]["responses"]


def test_an_unexpected_failure_is_a_problem_without_internals(tmp_path: Path) -> None:
    broken = f"sqlite:///{tmp_path / 'no' / 'folder' / 'db.sqlite3'}"
    settings = Settings(data_dir=tmp_path, database_url=broken, migrate_on_startup=False)
    with TestClient(create_app(settings), raise_server_exceptions=False) as client:
        response = client.get("/v1/surgeries", headers={"Authorization": "Bearer ssts_x"})
    body = assert_problem(response, 500, "internal-error", "logged on the server")
    assert "sqlite" not in response.text.lower() and "Traceback" not in response.text
    assert set(body) == {"type", "title", "status", "detail"}
