"""Every /v1 route needs a valid bearer token, and an organisation sees only its own surgeries."""

import hashlib
import re
from collections.abc import Callable

import pytest
from sqlalchemy import select

from server.auth.models import ApiToken
from server.auth.service import revoke_token
from server.db.engine import transaction
from server.runtime import Runtime
from server.storage import LocalStorage

from ..helpers import Inputs, assert_problem, stored_files, upload_count
from ..testclient import TestClient

SOME_ID = "00000000-0000-4000-8000-000000000000"
# Every /v1 route, as OpenAPI names it; the tests fill each {parameter} with SOME_ID (or 0 for a frame).
TEMPLATES = [
    ("get", "/v1/surgeries"),
    ("post", "/v1/surgeries"),
    ("get", "/v1/surgeries/{surgery_id}"),
    ("delete", "/v1/surgeries/{surgery_id}"),
    ("put", "/v1/surgeries/{surgery_id}/video"),
    ("put", "/v1/surgeries/{surgery_id}/joints"),
    ("delete", "/v1/surgeries/{surgery_id}/video"),
    ("delete", "/v1/surgeries/{surgery_id}/joints"),
    ("post", "/v1/surgeries/{surgery_id}/jobs"),
    ("get", "/v1/surgeries/{surgery_id}/jobs"),
    ("get", "/v1/jobs/{job_id}"),
    ("post", "/v1/jobs/{job_id}/cancel"),
    ("get", "/v1/surgeries/{surgery_id}/calibration"),
    ("get", "/v1/surgeries/{surgery_id}/calibrations/{calibration_id}/trace"),
    ("get", "/v1/surgeries/{surgery_id}/calibrations/{calibration_id}/overview.png"),
    ("get", "/v1/surgeries/{surgery_id}/calibrations/{calibration_id}/labels/{frame}.png"),
    ("get", "/v1/surgeries/{surgery_id}/models"),
    ("get", "/v1/surgeries/{surgery_id}/models/{model_id}"),
    ("get", "/v1/surgeries/{surgery_id}/models/{model_id}/checkpoint"),
    ("get", "/v1/surgeries/{surgery_id}/segmentations"),
    ("get", "/v1/surgeries/{surgery_id}/segmentations/{segmentation_id}/masks/{frame}.png"),
    ("get", "/v1/surgeries/{surgery_id}/frames/{frame}.jpg"),
    ("get", "/v1/surgeries/{surgery_id}/frames.zip"),
    ("get", "/v1/surgeries/{surgery_id}/frames/{frame}/mask.png"),
    ("post", "/v1/surgeries/{surgery_id}/frames/{frame}/link"),
    ("get", "/v1/surgeries/{surgery_id}/masks"),
    ("patch", "/v1/surgeries/{surgery_id}"),
    ("put", "/v1/surgeries/{surgery_id}/corrections"),
    ("get", "/v1/surgeries/{surgery_id}/corrections"),
    ("get", "/v1/surgeries/{surgery_id}/corrections/{frame}/mask.png"),
    ("delete", "/v1/surgeries/{surgery_id}/corrections/{frame}"),
    ("get", "/v1/surgeries/{surgery_id}/suggested-frames"),
]


def _fill(template: str) -> str:
    return re.sub(r"\{(\w+)\}", lambda m: "0" if m.group(1) == "frame" else SOME_ID, template)


ROUTES = [(method, _fill(template)) for method, template in TEMPLATES]


@pytest.mark.parametrize(("method", "path"), ROUTES)
def test_no_token_is_401(client: TestClient, method: str, path: str) -> None:
    response = client.request(method, path)
    assert_problem(response, 401, "token-missing", "Authorization: Bearer")
    assert response.headers["www-authenticate"] == "Bearer"


def test_every_v1_route_is_covered_here(client: TestClient) -> None:
    paths = client.get("/openapi.json").json()["paths"]
    listed = {(m, p) for p, item in paths.items() for m in item if p.startswith("/v1/")}
    tested = set(TEMPLATES)
    assert listed == tested


@pytest.mark.parametrize(
    "header",
    ["Bearer ssts_not-a-token", "Bearer ", "Basic dXNlcjpwYXNz", "ssts_bare-token-without-scheme"],
)
def test_bad_token_is_401(client: TestClient, header: str) -> None:
    response = client.get("/v1/surgeries", headers={"Authorization": header})
    assert response.status_code == 401
    assert response.json()["type"] in ("/problems/token-invalid", "/problems/token-missing")


def test_unknown_token_says_how_to_get_one(client: TestClient) -> None:
    response = client.get("/v1/surgeries", headers={"Authorization": "Bearer ssts_nope"})
    assert_problem(response, 401, "token-invalid", "ssts token create")


def test_revoked_token_is_401(client: TestClient, runtime: Runtime, make_token: Callable[..., str]) -> None:
    secret = make_token("org-a", "laptop")
    headers = {"Authorization": f"Bearer {secret}"}
    assert client.get("/v1/surgeries", headers=headers).status_code == 200
    with transaction(runtime.sessions) as session:
        token_id = session.scalars(select(ApiToken.id)).one()
        revoke_token(session, token_id)
    assert_problem(client.get("/v1/surgeries", headers=headers), 401, "token-invalid", "revoked")


def test_tokens_are_stored_hashed(client: TestClient, runtime: Runtime, make_token: Callable[..., str]) -> None:
    secret = make_token("org-a")
    with transaction(runtime.sessions) as session:
        token = session.scalars(select(ApiToken)).one()
        assert token.token_hash == hashlib.sha256(secret.encode()).hexdigest()
        assert secret not in (token.token_hash, token.prefix, token.name)
        assert secret.startswith(token.prefix)


def test_two_tokens_of_one_organisation_see_the_same_surgeries(
    client: TestClient, make_token: Callable[..., str], auth: dict[str, str], surgery_id: str
) -> None:
    colleague = {"Authorization": f"Bearer {make_token('org-a', 'colleague')}"}
    assert client.get(f"/v1/surgeries/{surgery_id}", headers=colleague).status_code == 200


class TestAnotherOrganisation:
    """org-b's token on org-a's surgery: 404 (not 403: org-b cannot even learn that it exists)."""

    def test_get(self, client: TestClient, other_auth: dict[str, str], surgery_id: str) -> None:
        assert_problem(client.get(f"/v1/surgeries/{surgery_id}", headers=other_auth), 404, "surgery-not-found")

    def test_list(
        self, client: TestClient, auth: dict[str, str], other_auth: dict[str, str], surgery_id: str
    ) -> None:
        assert client.get("/v1/surgeries", headers=other_auth).json()["total"] == 0
        assert [s["id"] for s in client.get("/v1/surgeries", headers=auth).json()["items"]] == [surgery_id]

    def test_delete(
        self, client: TestClient, auth: dict[str, str], other_auth: dict[str, str], surgery_id: str
    ) -> None:
        assert_problem(client.delete(f"/v1/surgeries/{surgery_id}", headers=other_auth), 404, "surgery-not-found")
        assert client.get(f"/v1/surgeries/{surgery_id}", headers=auth).status_code == 200

    @pytest.mark.parametrize("kind", ["video", "joints"])
    def test_upload(
        self,
        client: TestClient,
        runtime: Runtime,
        storage: LocalStorage,
        other_auth: dict[str, str],
        surgery_id: str,
        inputs: Inputs,
        kind: str,
    ) -> None:
        data = inputs.video if kind == "video" else inputs.joints
        response = client.put(f"/v1/surgeries/{surgery_id}/{kind}", content=data, headers=other_auth)
        assert_problem(response, 404, "surgery-not-found")
        assert upload_count(runtime) == 0
        assert stored_files(storage) == []

    @pytest.mark.parametrize("kind", ["video", "joints"])
    def test_delete_upload(
        self, client: TestClient, auth: dict[str, str], other_auth: dict[str, str], surgery_id: str, inputs: Inputs,
        kind: str,
    ) -> None:
        data = inputs.video if kind == "video" else inputs.joints
        assert client.put(f"/v1/surgeries/{surgery_id}/{kind}", content=data, headers=auth).status_code == 200
        response = client.delete(f"/v1/surgeries/{surgery_id}/{kind}", headers=other_auth)
        assert_problem(response, 404, "surgery-not-found")
        assert client.get(f"/v1/surgeries/{surgery_id}", headers=auth).json()[kind] is not None
