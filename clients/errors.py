"""The client's errors: one `ApiError` for every error answer of the service, built from its
RFC 9457 problem, and a few errors of the client's own, all under `ClientError`."""

from __future__ import annotations

import contextlib
import json
from typing import TYPE_CHECKING, Any

import httpx

if TYPE_CHECKING:
    from .models import Job

# The problem members every problem has; the rest are the problem's extension members.
_CORE_MEMBERS = ("type", "title", "status", "detail")


class ClientError(Exception):
    """Base of every error the client raises; its message is one line, fit to show a user."""


class ApiError(ClientError):
    """The service answered with an error: an RFC 9457 problem (docs/api.md, "Errors").

    Attributes:
        status: the HTTP status code.
        type: the problem type, a relative URI such as `/problems/video-unreadable`
            (`about:blank` when the answer was not a problem, e.g. from a proxy).
        title: a short summary of the kind of problem.
        detail: what went wrong in this request and what to change.
        extra: the problem's extension members (`field`, `errors`, `limit_bytes`, `missing`, ...).
        method, url: the request that failed.
    """

    def __init__(
        self,
        status: int,
        type: str,
        title: str,
        detail: str,
        extra: dict[str, Any] | None = None,
        *,
        method: str = "",
        url: str = "",
    ) -> None:
        super().__init__(detail or title)
        self.status = status
        self.type = type
        self.title = title
        self.detail = detail
        self.extra: dict[str, Any] = dict(extra or {})
        self.method = method
        self.url = url

    @property
    def slug(self) -> str:
        """The last part of `type`: `video-unreadable` for `/problems/video-unreadable`."""
        return self.type.rstrip("/").rsplit("/", 1)[-1]

    def __str__(self) -> str:
        return " ".join((self.detail or f"{self.status} {self.title}").split())

    def __repr__(self) -> str:
        return f"ApiError(status={self.status}, type={self.type!r}, detail={self.detail!r})"

    @classmethod
    def from_response(cls, response: httpx.Response) -> ApiError:
        """The error of an error answer; the body must have been read."""
        request = response.request
        method, url = request.method, str(request.url)
        body: Any = None
        with contextlib.suppress(ValueError):
            body = json.loads(response.content)
        if isinstance(body, dict) and isinstance(body.get("detail"), str):
            extra = {k: v for k, v in body.items() if k not in _CORE_MEMBERS}
            return cls(
                int(body.get("status") or response.status_code),
                str(body.get("type") or "about:blank"),
                str(body.get("title") or response.reason_phrase),
                body["detail"],
                extra,
                method=method,
                url=url,
            )
        # Not a problem: something between us and the service (a proxy, a load balancer) answered.
        text = " ".join(response.text.split())[:200]
        detail = f"{response.status_code} {response.reason_phrase} from {method} {url}" + (f": {text}" if text else "")
        return cls(response.status_code, "about:blank", response.reason_phrase, detail, method=method, url=url)


class ConnectionFailed(ClientError):
    """The service could not be reached, or did not answer in time; the message names the URL."""

    def __init__(self, message: str, url: str) -> None:
        super().__init__(message)
        self.url = url


class JobFailed(ClientError):
    """A job that was waited for ended `failed` or `cancelled`; `job` is its final state."""

    def __init__(self, job: Job) -> None:
        if job.status == "cancelled":
            message = f"job {job.id} ({job.kind}) was cancelled"
        else:
            reason = job.error.message if job.error is not None else (job.message or "no error message")
            message = f"job {job.id} ({job.kind}) failed: {reason}"
        super().__init__(" ".join(message.split()))
        self.job = job


class JobTimeout(ClientError, TimeoutError):
    """A job was still unfinished when the wait's timeout ran out; `job` is its last state."""

    def __init__(self, job: Job, timeout: float) -> None:
        super().__init__(f"job {job.id} is still {job.status} after {timeout:g} s (progress {job.progress:.0%})")
        self.job = job
