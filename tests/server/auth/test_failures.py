"""Failed token checks per client address: past the limit, 429 with Retry-After; valid tokens,
requests without credentials and other addresses are not held back."""

from __future__ import annotations

import uuid
from collections.abc import Iterator

import pytest

from server.app import create_app
from server.auth.failures import AuthFailures
from server.config import Settings

from ..helpers import assert_problem
from ..testclient import TestClient

Headers = dict[str, str]
WRONG = {"Authorization": "Bearer ssts_not-a-token"}


@pytest.fixture
def strict(settings: Settings, client: TestClient) -> Iterator[TestClient]:
    """The app with a limit of 3 failed token checks a minute, on the suite's database."""
    limited = settings.model_copy(update={"migrate_on_startup": False, "auth_failures_max": 3})
    with TestClient(create_app(limited), client=("203.0.113.7", 40000)) as strict_client:
        yield strict_client


def test_failed_token_checks_past_the_limit_are_refused_with_429(strict: TestClient, auth: Headers) -> None:
    for _ in range(3):
        assert_problem(strict.get("/v1/surgeries", headers=WRONG), 401, "token-invalid")
    response = strict.get("/v1/surgeries", headers=WRONG)
    problem = assert_problem(response, 429, "too-many-auth-failures", "more than 3 requests", "retry after")
    assert 55 <= int(response.headers["retry-after"]) <= 60
    assert problem["retry_after_s"] == int(response.headers["retry-after"])
    # Every way in counts: the export lane, a Label Studio route's Basic credentials.
    masks = f"/v1/surgeries/{uuid.uuid4()}/masks?format=coco"
    assert_problem(strict.get(masks, headers=WRONG), 429, "too-many-auth-failures")
    assert_problem(strict.get("/labelstudio/health", auth=("labeller", "wrong")), 429, "too-many-auth-failures")
    # A valid token from the same address is served; a request without credentials is told what to send.
    assert strict.get("/v1/surgeries", headers=auth).status_code == 200
    assert_problem(strict.get("/v1/surgeries"), 401, "token-missing")


def test_other_addresses_are_not_refused(strict: TestClient, settings: Settings) -> None:
    for _ in range(5):
        strict.get("/v1/surgeries", headers=WRONG)
    with TestClient(strict.app, client=("198.51.100.9", 40000)) as elsewhere:
        assert_problem(elsewhere.get("/v1/surgeries", headers=WRONG), 401, "token-invalid")


def test_failures_leave_the_window_and_the_address_is_heard_again() -> None:
    now = [1000.0]
    failures = AuthFailures(max_failures=2, window_s=60.0, clock=lambda: now[0])
    assert failures.fail("a") is None
    now[0] += 10
    assert failures.fail("a") is None
    now[0] += 10
    # Refused; the refusal counts too, so the address is heard again once the second and this one
    # are all that is left in the window: when the failure of t = 1010 leaves it.
    assert failures.fail("a") == pytest.approx(50.0)
    assert failures.fail("b") is None  # another address
    now[0] += 50
    assert failures.fail("a") is None
    now[0] += 1
    assert failures.fail("a") == pytest.approx(59.0)
