"""CORS: labelling tools' editors (Label Studio loads every image with crossorigin="anonymous",
first by XHR into a blob) read frames, masks and exports from a page of another origin."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from server.app import create_app
from server.config import Settings

from ..testclient import TestClient
from .conftest import Segmented

Headers = dict[str, str]
LABEL_STUDIO = "http://127.0.0.1:8080"


@pytest.fixture
def listed_client(settings: Settings, client: TestClient) -> Iterator[TestClient]:
    """An API on the same database that lets only Label Studio's origin read its answers."""
    with TestClient(create_app(settings.model_copy(update={"cors_origins": [LABEL_STUDIO]}))) as listed:
        yield listed


def routes(s: Segmented) -> list[str]:
    base = f"/v1/surgeries/{s.surgery_id}"
    return [f"{base}/frames/1.jpg", f"{base}/frames/1/mask.png", f"{base}/masks?format=labelstudio",
            f"{base}/masks?format=coco"]


def test_any_origin_reads_frames_masks_and_exports_by_default(
    client: TestClient, auth: Headers, segmented: Segmented
) -> None:
    for url in routes(segmented):
        response = client.get(url, headers={**auth, "Origin": LABEL_STUDIO})
        assert response.status_code == 200, (url, response.text)
        assert response.headers["access-control-allow-origin"] == "*", url
        assert "access-control-allow-credentials" not in response.headers
    # A signed link, as Label Studio's browser fetches it: no token, no cookie.
    image = client.get(routes(segmented)[2], headers=auth).json()[1]["data"]["image"]
    signed = client.get(image.removeprefix("http://testserver"), headers={"Origin": LABEL_STUDIO})
    assert signed.status_code == 200
    assert signed.headers["access-control-allow-origin"] == "*"


def test_errors_carry_the_header_too(client: TestClient, segmented: Segmented) -> None:
    # Without it a browser hides the problem+json from the page, and the labeller sees nothing.
    response = client.get(routes(segmented)[0], headers={"Origin": LABEL_STUDIO})
    assert response.status_code == 401
    assert response.headers["access-control-allow-origin"] == "*"


def test_preflight_is_answered(client: TestClient, segmented: Segmented) -> None:
    response = client.options(
        routes(segmented)[2],
        headers={"Origin": LABEL_STUDIO, "Access-Control-Request-Method": "GET",
                 "Access-Control-Request-Headers": "authorization"},
    )
    assert response.status_code == 200, response.text
    assert response.headers["access-control-allow-origin"] == "*"
    assert "GET" in response.headers["access-control-allow-methods"]
    assert "authorization" in response.headers["access-control-allow-headers"].lower()
    assert "access-control-allow-credentials" not in response.headers


def test_listed_origins_are_echoed_with_vary(
    listed_client: TestClient, auth: Headers, segmented: Segmented
) -> None:
    for url in routes(segmented):
        response = listed_client.get(url, headers={**auth, "Origin": LABEL_STUDIO})
        assert response.status_code == 200, (url, response.text)
        assert response.headers["access-control-allow-origin"] == LABEL_STUDIO
        assert "origin" in response.headers["vary"].lower()
        other = listed_client.get(url, headers={**auth, "Origin": "http://elsewhere.example"})
        assert other.status_code == 200
        assert "access-control-allow-origin" not in other.headers
    refused = listed_client.options(
        routes(segmented)[0], headers={"Origin": "http://elsewhere.example", "Access-Control-Request-Method": "GET"}
    )
    assert refused.status_code == 400
    assert "access-control-allow-origin" not in refused.headers


@pytest.mark.parametrize(
    ("value", "origins"),
    [("*", ["*"]), ("https://a.example, http://b.example:8080/", ["https://a.example", "http://b.example:8080"]),
     ("", [])],
)
def test_the_setting_is_a_comma_separated_list(monkeypatch: pytest.MonkeyPatch, value: str, origins: list[str]) -> None:
    monkeypatch.setenv("SSTS_CORS_ORIGINS", value)
    assert Settings().cors_origins == origins


@pytest.mark.parametrize("value", ["label.example.org", "https://label.example.org/projects", "ftp://x.example"])
def test_a_value_that_is_not_an_origin_is_refused(monkeypatch: pytest.MonkeyPatch, value: str) -> None:
    monkeypatch.setenv("SSTS_CORS_ORIGINS", value)
    with pytest.raises(ValueError, match="is not an origin"):
        Settings()
