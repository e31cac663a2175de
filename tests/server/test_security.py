"""Security headers on every answer, documentation pages that work offline under a strict
Content-Security-Policy, and links never built from an unchecked Host header."""

from __future__ import annotations

import base64
import hashlib
import re
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from server.app import create_app
from server.config import Settings

from .exports import conftest as export_fixtures
from .exports.conftest import Segmented
from .helpers import assert_problem
from .live import live_server
from .testclient import TestClient

video_surgery = export_fixtures.video_surgery
segmented = export_fixtures.segmented

Headers = dict[str, str]


def _assert_security_headers(response: httpx.Response) -> None:
    assert response.headers["x-content-type-options"] == "nosniff", response.request.url
    assert response.headers["referrer-policy"] == "no-referrer", response.request.url
    assert "content-security-policy" in response.headers, response.request.url


def test_every_answer_carries_the_security_headers(
    client: TestClient, auth: Headers, segmented: Segmented
) -> None:
    base = f"/v1/surgeries/{segmented.surgery_id}"
    answers = [
        client.get("/healthz"),
        client.get("/v1/surgeries", headers=auth),
        client.get(f"{base}/masks", params={"format": "coco"}, headers=auth),  # the export lane
        client.get(f"{base}/frames/1.jpg", headers=auth),
        client.get("/v1/surgeries"),  # 401
        client.get("/v1/nothing", headers=auth),  # 404
        client.patch("/v1/surgeries", headers=auth),  # 405
        client.get("/openapi.json"),
    ]
    for response in answers:
        assert response.status_code < 500, response.text
        _assert_security_headers(response)
    api = answers[1].headers["content-security-policy"]
    assert "default-src 'none'" in api and "frame-ancestors 'none'" in api


def test_an_unexpected_failure_carries_them_too(tmp_path: Path) -> None:
    unreachable = "postgresql+psycopg://ssts@127.0.0.1:1/none"  # nothing listens on port 1
    settings = Settings(data_dir=tmp_path, database_url=unreachable, migrate_on_startup=False,
                        worker_in_process=False)
    with TestClient(create_app(settings), raise_server_exceptions=False) as broken:
        response = broken.get("/v1/surgeries", headers={"Authorization": "Bearer ssts_x"})
    assert_problem(response, 500, "internal-error")
    _assert_security_headers(response)
    assert response.headers["connection"] == "close"


@pytest.mark.parametrize("page", ["/docs", "/redoc"])
def test_the_documentation_pages_load_nothing_from_elsewhere(client: TestClient, page: str) -> None:
    response = client.get(page)
    assert response.status_code == 200
    html = response.text
    assert "cdn." not in html and "googleapis" not in html
    urls = re.findall(r'(?:src|href|spec-url)="([^"]+)"', html) + re.findall(r"url: '([^']+)'", html)
    assert urls, html
    for url in urls:
        assert url.startswith("/"), url  # this server's own files
        served = client.get(url)
        assert served.status_code == 200, url
        _assert_security_headers(served)
    scripts = [u for u in urls if u.endswith(".js")]
    assert scripts and all(len(client.get(u).content) > 500_000 for u in scripts)  # the real bundles


@pytest.mark.parametrize("page", ["/docs", "/redoc"])
def test_the_documentation_pages_allow_only_their_own_scripts(client: TestClient, page: str) -> None:
    response = client.get(page)
    _assert_security_headers(response)
    policy = dict(part.strip().split(" ", 1) for part in response.headers["content-security-policy"].split(";"))
    assert policy["default-src"] == "'none'"
    allowed = policy["script-src"].split()
    assert "'unsafe-inline'" not in allowed and "'unsafe-eval'" not in allowed
    inline = re.findall(r"<script>(.*?)</script>", response.text, re.DOTALL)
    for script in inline:  # each inline script is allowed by its hash, nothing else is
        digest = base64.b64encode(hashlib.sha256(script.encode()).digest()).decode()
        assert f"'sha256-{digest}'" in allowed
    assert len(allowed) == 1 + len(inline)  # 'self' and the hashes
    assert policy["connect-src"] == "'self'"  # Swagger UI's "Try it out" reaches this server only


def test_swagger_ui_calls_no_validator_service(client: TestClient) -> None:
    assert '"validatorUrl": null' in client.get("/docs").text


class TestHosts:
    def test_a_host_not_allowed_is_refused_and_no_link_names_it(
        self, client: TestClient, auth: Headers, segmented: Segmented
    ) -> None:
        path = f"/v1/surgeries/{segmented.surgery_id}/frames/1/link"
        response = client.post(path, headers={**auth, "Host": "attacker.example"})
        assert_problem(response, 400, "host-not-allowed", "'attacker.example'", "SSTS_ALLOWED_HOSTS")
        assert "attacker.example/" not in response.text
        export = client.get(f"/v1/surgeries/{segmented.surgery_id}/masks", params={"format": "labelstudio"},
                            headers={**auth, "Host": "attacker.example"})
        assert_problem(export, 400, "host-not-allowed")

    @pytest.mark.parametrize("host", ["localhost:8000", "127.0.0.1", "[::1]:8000", "testserver"])
    def test_the_local_names_are_allowed_by_default(self, client: TestClient, auth: Headers, host: str) -> None:
        assert client.get("/v1/surgeries", headers={**auth, "Host": host}).status_code == 200

    def test_health_checks_answer_any_host(self, client: TestClient) -> None:
        # Orchestrators probe a pod by its address.
        assert client.get("/healthz", headers={"Host": "10.1.2.3:8000"}).status_code == 200
        assert client.get("/readyz", headers={"Host": "10.1.2.3:8000"}).status_code == 200

    @pytest.fixture
    def listed(self, settings: Settings, client: TestClient) -> Iterator[TestClient]:
        update = {"migrate_on_startup": False, "allowed_hosts": ["ssts.example.org", "*.lab.example.org"]}
        with TestClient(create_app(settings.model_copy(update=update)), base_url="http://ssts.example.org") as c:
            yield c

    def test_the_listed_hosts_and_their_subdomains(
        self, listed: TestClient, auth: Headers, segmented: Segmented
    ) -> None:
        path = f"/v1/surgeries/{segmented.surgery_id}/frames/1/link"
        for host in ("ssts.example.org", "gpu1.lab.example.org:8000"):
            link = listed.post(path, headers={**auth, "Host": host})
            assert link.status_code == 200, link.text
            assert link.json()["image"].startswith(f"http://{host}/"), link.text
        assert_problem(listed.get("/v1/surgeries", headers={**auth, "Host": "localhost"}), 400, "host-not-allowed")

    def test_with_a_public_url_any_host_is_answered_and_links_use_the_url(
        self, settings: Settings, client: TestClient, auth: Headers, segmented: Segmented
    ) -> None:
        update = {"migrate_on_startup": False, "public_url": "https://ssts.example.org"}
        with TestClient(create_app(settings.model_copy(update=update))) as public:
            link = public.post(f"/v1/surgeries/{segmented.surgery_id}/frames/1/link",
                               headers={**auth, "Host": "internal:8000"})
        assert link.status_code == 200, link.text
        assert link.json()["image"].startswith("https://ssts.example.org/v1/")

    def test_a_real_server_refuses_a_foreign_host(self, settings: Settings, client: TestClient,
                                                  auth: Headers) -> None:
        app = create_app(settings.model_copy(update={"migrate_on_startup": False}))
        with live_server(app) as live, httpx.Client(base_url=live.url, headers=auth) as api:
            assert api.get("/v1/surgeries").status_code == 200  # Host: 127.0.0.1:PORT
            assert_problem(api.get("/v1/surgeries", headers={"Host": "attacker.example"}), 400, "host-not-allowed")


@pytest.mark.parametrize(
    ("value", "hosts"),
    [("ssts.example.org, 10.0.0.5", ["ssts.example.org", "10.0.0.5"]), ("*", ["*"]), ("", None),
     ("*.Example.org", ["*.example.org"])],
)
def test_allowed_hosts_setting(monkeypatch: pytest.MonkeyPatch, value: str, hosts: list[str] | None) -> None:
    monkeypatch.setenv("SSTS_ALLOWED_HOSTS", value)
    assert Settings().allowed_hosts == hosts


@pytest.mark.parametrize("value", ["ssts.*.org", "*example.org"])
def test_an_allowed_host_that_is_not_a_pattern_is_refused(monkeypatch: pytest.MonkeyPatch, value: str) -> None:
    monkeypatch.setenv("SSTS_ALLOWED_HOSTS", value)
    with pytest.raises(ValueError, match="is not a host pattern"):
        Settings()


def test_the_default_hosts_follow_the_public_url() -> None:
    assert Settings().trusted_hosts == ["localhost", "127.0.0.1", "[::1]", "testserver"]
    assert Settings(public_url="https://ssts.example.org").trusted_hosts == ["*"]
