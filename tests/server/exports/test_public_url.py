"""SSTS_PUBLIC_URL: the address labellers use (a proxy, TLS, another host name) starts every link."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from server.app import create_app
from server.config import Settings

from ..testclient import TestClient
from .conftest import Segmented

Headers = dict[str, str]
PUBLIC = "https://ssts.example.org/api"


@pytest.fixture
def public_client(settings: Settings, client: TestClient) -> Iterator[TestClient]:
    with TestClient(create_app(settings.model_copy(update={"public_url": PUBLIC}))) as public:
        yield public


def test_export_links_start_with_the_public_url(
    public_client: TestClient, auth: Headers, segmented: Segmented
) -> None:
    base = f"/v1/surgeries/{segmented.surgery_id}"
    for links in ("signed", "plain"):
        # Host is what the request came to; it must not leak into the links.
        tasks = public_client.get(f"{base}/masks", params={"format": "labelstudio", "links": links},
                                  headers={**auth, "Host": "internal:8000"}).json()
        for task in tasks:
            assert task["data"]["image"].startswith(f"{PUBLIC}{base}/frames/{task['data']['frame']}.jpg"), task
    link = public_client.post(f"{base}/frames/1/link", headers=auth).json()
    assert link["image"].startswith(f"{PUBLIC}{base}/frames/1.jpg?")
    assert link["mask"].startswith(f"{PUBLIC}{base}/frames/1/mask.png?")
    # Behind the proxy the path is the server's own: the signed link opens the frame.
    local = link["image"].removeprefix(PUBLIC)
    assert public_client.get(local).status_code == 200


def test_without_it_links_follow_the_request(client: TestClient, auth: Headers, segmented: Segmented) -> None:
    link = client.post(f"/v1/surgeries/{segmented.surgery_id}/frames/1/link", headers=auth).json()
    assert link["image"].startswith("http://testserver/v1/")


@pytest.mark.parametrize("url", ["ssts.example.org", "https://ssts.example.org/?x=1", "file:///tmp"])
def test_a_public_url_that_is_not_one_is_refused(monkeypatch: pytest.MonkeyPatch, url: str) -> None:
    monkeypatch.setenv("SSTS_PUBLIC_URL", url)
    with pytest.raises(ValueError, match="public_url must be an absolute"):
        Settings()


def test_a_trailing_slash_is_dropped(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SSTS_PUBLIC_URL", "https://ssts.example.org/")
    assert Settings().public_url == "https://ssts.example.org"
