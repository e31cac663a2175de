"""Signed links (server/auth/links.py): the signature itself, the key, and the frame and mask
routes opened by a link without a token — that path only, until it expires."""

from __future__ import annotations

import base64
import hashlib
import hmac
import stat
import time
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

import cv2
import numpy as np
import pytest
from sqlalchemy import select

from server.auth.errors import LinkExpired, LinkInvalid
from server.auth.links import KEY_FILE_NAME, LinkSigner, canonical_resource, load_or_create_key, signer_from_settings
from server.auth.models import Organisation
from server.config import Settings
from server.db.engine import transaction
from server.runtime import Runtime

from ..exports.conftest import Segmented
from ..helpers import assert_problem
from ..testclient import TestClient

Headers = dict[str, str]
KEY = b"k" * 32
PATH = "/v1/surgeries/e42d865d-a879-43e3-8d77-f5057965661f/frames/1.jpg"


def split_link(link: str) -> tuple[str, int, str]:
    """(path, expires, signature) of a signed link."""
    url = urlsplit(link)
    query = parse_qs(url.query)
    return url.path, int(query["expires"][0]), query["signature"][0]


# The signature on its own.


def test_the_signature_is_hmac_sha256_of_organisation_path_and_expiry() -> None:
    signer = LinkSigner(KEY, ttl_s=3600)
    path, expires, signature = split_link(signer.sign(7, PATH, expires=2_000_000_000))
    assert (path, expires) == (PATH, 2_000_000_000)
    # The message as docs/api.md states it, computed here with hmac directly.
    message = f"ssts-link-v1\n7\n{PATH}\n2000000000".encode()
    expected = base64.urlsafe_b64encode(hmac.new(KEY, message, hashlib.sha256).digest()).rstrip(b"=").decode()
    assert signature == expected and "=" not in signature


def test_a_genuine_link_is_accepted_until_it_expires() -> None:
    signer = LinkSigner(KEY, ttl_s=3600)
    _, expires, signature = split_link(signer.sign(7, PATH))
    signer.check(7, PATH, expires, signature)
    signer.check(7, PATH, expires, signature, now=expires - 1)
    with pytest.raises(LinkExpired, match="export again"):
        signer.check(7, PATH, expires, signature, now=expires)


@pytest.mark.parametrize(
    ("organisation", "resource", "shift", "flip"),
    [
        (8, PATH, 0, False),  # another organisation
        (7, PATH.replace("/1.jpg", "/2.jpg"), 0, False),  # another frame
        (7, PATH.replace("e42d865d", "e42d865e"), 0, False),  # another surgery
        (7, PATH.replace(".jpg", "/mask.png"), 0, False),  # another route
        (7, PATH + "?segmentation_id=x", 0, False),  # another query
        (7, PATH, 3600, False),  # a later expiry
        (7, PATH, 0, True),  # an altered signature
    ],
)
def test_anything_changed_is_invalid(organisation: int, resource: str, shift: int, flip: bool) -> None:
    signer = LinkSigner(KEY, ttl_s=3600)
    _, expires, signature = split_link(signer.sign(7, PATH))
    if flip:
        signature = ("A" if signature[0] != "A" else "B") + signature[1:]
    with pytest.raises(LinkInvalid):
        signer.check(organisation, resource, expires + shift, signature)


def test_a_forged_expired_link_is_invalid_not_expired() -> None:
    signer = LinkSigner(KEY, ttl_s=3600)
    with pytest.raises(LinkInvalid):
        signer.check(7, PATH, int(time.time()) - 10, "bm90LWEtc2lnbmF0dXJl")


def test_another_key_does_not_verify() -> None:
    _, expires, signature = split_link(LinkSigner(KEY, 3600).sign(7, PATH))
    with pytest.raises(LinkInvalid):
        LinkSigner(b"j" * 32, 3600).check(7, PATH, expires, signature)


@pytest.mark.parametrize("ttl", [1, 60, 3600, 7 * 24 * 3600])
def test_expiry_is_at_least_the_ttl_and_rounded(ttl: int) -> None:
    signer = LinkSigner(KEY, ttl_s=ttl)
    now = 1_765_000_123.7
    step = max(1, min(3600, ttl // 100))
    expires = signer.expiry(now)
    assert int(now) + ttl <= expires < int(now) + ttl + step and expires % step == 0
    assert signer.expiry(now + 0.2) == expires or step == 1


def test_query_parameters_are_signed_in_a_canonical_order() -> None:
    signer = LinkSigner(KEY, ttl_s=3600)
    link = signer.sign(7, PATH, {"segmentation_id": "b", "a": "1"}, expires=2_000_000_000)
    url = urlsplit(link)
    params = [tuple(p.split("=", 1)) for p in url.query.split("&")]
    assert [k for k, _ in params] == ["a", "segmentation_id", "expires", "signature"]
    resource = canonical_resource(url.path, reversed([(k, v) for k, v in params]))
    assert resource == PATH + "?a=1&segmentation_id=b"
    signer.check(7, resource, 2_000_000_000, parse_qs(url.query)["signature"][0])


# The key.


def test_the_key_file_is_made_once_private_and_reused(tmp_path: Path) -> None:
    path = tmp_path / "data" / KEY_FILE_NAME
    key = load_or_create_key(path)
    assert len(key) >= 32 and stat.S_IMODE(path.stat().st_mode) == 0o600
    assert stat.S_IMODE(path.parent.stat().st_mode) == 0o700  # the folder it made too
    assert load_or_create_key(path) == key
    assert [p.name for p in path.parent.iterdir()] == [KEY_FILE_NAME]  # no temporary file left


def test_a_set_key_is_used_and_shared(tmp_path: Path) -> None:
    secret = "s" * 40
    one = signer_from_settings(Settings(data_dir=tmp_path / "a", url_signing_key=secret, signed_url_ttl_s=60))
    two = signer_from_settings(Settings(data_dir=tmp_path / "b", url_signing_key=secret))
    assert one.sign(1, PATH, expires=5) == two.sign(1, PATH, expires=5)
    assert one.ttl_s == 60 and two.ttl_s == 7 * 24 * 3600
    assert not (tmp_path / "a").exists()  # no key file when the key is set
    made = signer_from_settings(Settings(data_dir=tmp_path / "c"))
    assert made.key == (tmp_path / "c" / KEY_FILE_NAME).read_text().strip().encode()


def test_the_settings_come_from_ssts_variables(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("SSTS_URL_SIGNING_KEY", "v" * 32)
    monkeypatch.setenv("SSTS_SIGNED_URL_TTL_S", "120")
    settings = Settings(data_dir=tmp_path)
    assert settings.url_signing_key is not None and settings.url_signing_key.get_secret_value() == "v" * 32
    assert "v" * 32 not in repr(settings)  # a secret: not in logs
    assert signer_from_settings(settings) == LinkSigner(b"v" * 32, 120)


def test_a_short_key_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="url_signing_key"):
        Settings(data_dir=tmp_path, url_signing_key="short")


# Through HTTP.


def organisation_id(runtime: Runtime, name: str) -> int:
    with transaction(runtime.sessions) as session:
        return session.scalars(select(Organisation.id).where(Organisation.name == name)).one()


def exported_images(client: TestClient, s: Segmented, auth: Headers, **query: str) -> dict[int, str]:
    response = client.get(f"/v1/surgeries/{s.surgery_id}/masks", params={"format": "labelstudio", **query},
                          headers=auth)
    assert response.status_code == 200, response.text
    return {t["data"]["frame"]: t["data"]["image"] for t in response.json()}


def local(url: str) -> str:
    """The path and query of an absolute URL of the test server."""
    assert url.startswith("http://testserver/"), url
    return url.removeprefix("http://testserver")


def test_the_labelstudio_export_signs_its_image_urls(
    client: TestClient, auth: Headers, segmented: Segmented, runtime: Runtime
) -> None:
    images = exported_images(client, segmented, auth)
    for i, url in images.items():
        path, expires, _ = split_link(url)
        assert path == f"/v1/surgeries/{segmented.surgery_id}/frames/{i}.jpg"
        assert expires >= time.time() + runtime.settings.signed_url_ttl_s - 1
    plain = exported_images(client, segmented, auth, links="plain")
    assert all(url == images[i].split("?")[0] for i, url in plain.items())
    key_file = runtime.settings.data_dir / KEY_FILE_NAME
    assert stat.S_IMODE(key_file.stat().st_mode) == 0o600
    bad = client.get(f"/v1/surgeries/{segmented.surgery_id}/masks", params={"format": "labelstudio", "links": "x"},
                     headers=auth)
    assert_problem(bad, 422, "invalid-request", "links")


def test_a_signed_link_opens_its_frame_without_a_token(
    client: TestClient, auth: Headers, segmented: Segmented
) -> None:
    url = local(exported_images(client, segmented, auth)[1])
    response = client.get(url)
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "image/jpeg"
    assert response.content == client.get(url.split("?")[0], headers=auth).content


def test_a_signed_link_opens_nothing_else(
    client: TestClient, auth: Headers, segmented: Segmented, description: dict[str, object]
) -> None:
    url = local(exported_images(client, segmented, auth)[1])
    path, query = url.split("?")
    sid = segmented.surgery_id
    other = client.post("/v1/surgeries", json=description, headers=auth).json()["id"]
    for moved in (
        path.replace("/frames/1.jpg", "/frames/2.jpg"),  # frame 2 with frame 1's signature
        path.replace(sid, other),  # the same frame of another surgery of the organisation
        path.replace(sid, "00000000-0000-4000-8000-000000000000"),  # a surgery that does not exist
        path.replace("/frames/1.jpg", "/frames/1/mask.png"),  # the frame's mask
    ):
        assert_problem(client.get(f"{moved}?{query}"), 403, "link-invalid", "signature")
    tampered = query[:-1] + ("A" if query[-1] != "A" else "B")
    assert_problem(client.get(f"{path}?{tampered}"), 403, "link-invalid")
    later = query.replace("expires=", "expires=1")
    assert_problem(client.get(f"{path}?{later}"), 403, "link-invalid")
    only_expiry = query.split("&signature=")[0]
    assert_problem(client.get(f"{path}?{only_expiry}"), 403, "link-invalid")
    # Not a route that takes links: the bearer token is needed.
    assert_problem(client.get(f"/v1/surgeries/{sid}/masks?format=coco&{query}"), 401, "token-missing")
    # A token, when sent, is what counts: a wrong one is refused even with a good signature.
    bad = {"Authorization": "Bearer ssts_nope"}
    assert_problem(client.get(url, headers=bad), 401, "token-invalid")


def test_an_expired_link_says_to_export_again(
    client: TestClient, segmented: Segmented, runtime: Runtime
) -> None:
    signer = runtime.link_signer()
    path = f"/v1/surgeries/{segmented.surgery_id}/frames/1.jpg"
    org = organisation_id(runtime, "org-a")
    expired = signer.sign(org, path, expires=int(time.time()) - 1)
    assert_problem(client.get(expired), 403, "link-expired", "export again")
    assert client.get(signer.sign(org, path, expires=int(time.time()) + 60)).status_code == 200


def test_another_organisations_signature_does_not_open_the_surgery(
    client: TestClient, segmented: Segmented, runtime: Runtime, other_auth: Headers
) -> None:
    path = f"/v1/surgeries/{segmented.surgery_id}/frames/1.jpg"
    forged = runtime.link_signer().sign(organisation_id(runtime, "org-b"), path)
    assert_problem(client.get(forged), 403, "link-invalid")


def test_post_link_signs_the_frame_and_its_mask(
    client: TestClient, auth: Headers, other_auth: Headers, segmented: Segmented
) -> None:
    base = f"/v1/surgeries/{segmented.surgery_id}/frames"
    response = client.post(f"{base}/3/link", headers=auth)
    assert response.status_code == 200, response.text
    links = response.json()
    assert split_link(links["image"])[:2] == (f"{base}/3.jpg", links["expires"])
    assert split_link(links["mask"])[:2] == (f"{base}/3/mask.png", links["expires"])
    assert links["expires_at"].startswith(time.strftime("%Y-%m-%dT", time.gmtime(links["expires"])))
    image = client.get(local(links["image"]))
    assert image.status_code == 200 and image.headers["content-type"] == "image/jpeg"
    mask = client.get(local(links["mask"]))
    assert mask.status_code == 200 and mask.headers["content-type"] == "image/png"
    png = cv2.imdecode(np.frombuffer(mask.content, np.uint8), cv2.IMREAD_UNCHANGED)
    assert np.array_equal(png == 255, segmented.masks[3])
    # The signature covers the query: naming a segmentation needs a link of its own.
    named = local(links["mask"]) + f"&segmentation_id={segmented.segmentation_id}"
    assert_problem(client.get(named), 403, "link-invalid")
    assert_problem(client.post(f"{base}/3/link"), 401, "token-missing")
    assert_problem(client.post(f"{base}/3/link", headers=other_auth), 404, "surgery-not-found")
    assert_problem(client.post(f"{base}/30/link", headers=auth), 404, "frame-not-found", "frames 0-29")
