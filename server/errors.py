"""Domain errors and their one rendering: RFC 9457 problem+json.

A service raises a `ProblemError` subclass (`SurgeryNotFound`, `VideoUnreadable`, ...); the
handlers installed by `install_handlers` turn it, FastAPI's request validation errors,
Starlette's 404/405 and any unexpected exception into the same shape:
`{"type", "title", "status", "detail"}` plus extension members. Each route lists what it
can raise with `responses=problem_responses(...)`, so OpenAPI documents it.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from typing import Any, ClassVar

import sqlalchemy.exc
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.middleware.body_limit import MAX_BODY_SIZE_SCOPE_KEY
from starlette.routing import compile_path
from starlette.types import Scope

from .security import API_POLICY, SECURITY_HEADERS

PROBLEM_MEDIA_TYPE = "application/problem+json"
# Problem types are relative URI references (RFC 9457 §3.1.1), documented in docs/api.md.
TYPE_PREFIX = "/problems/"

log = logging.getLogger("ssts.server")


class Problem(BaseModel):
    """An RFC 9457 problem detail. Some problems add members (`errors`, `field`, `limit_bytes`)."""

    model_config = ConfigDict(extra="allow")

    type: str = Field(description="A URI reference naming the kind of problem; see docs/api.md.")
    title: str = Field(description="A short summary of the kind of problem.")
    status: int = Field(description="The HTTP status code.")
    detail: str = Field(description="What went wrong in this request, and what to change.")


class ProblemError(Exception):
    """Base of the errors the service raises on purpose; subclasses set status, slug, title."""

    status: ClassVar[int] = 500
    slug: ClassVar[str] = "internal-error"
    title: ClassVar[str] = "Internal server error"
    headers: ClassVar[dict[str, str]] = {}

    def __init__(self, detail: str, **extensions: Any) -> None:
        super().__init__(detail)
        self.detail = detail
        self.extensions = extensions

    @classmethod
    def type_uri(cls) -> str:
        return TYPE_PREFIX + cls.slug

    def to_problem(self) -> dict[str, Any]:
        return problem_body(self.status, self.slug, self.title, self.detail, **self.extensions)


class BadRequest(ProblemError):
    status = 400
    slug = "bad-request"
    title = "Bad request"


class Unauthorized(ProblemError):
    status = 401
    slug = "unauthorized"
    title = "Missing or invalid API token"
    headers: ClassVar[dict[str, str]] = {"WWW-Authenticate": "Bearer"}


class Forbidden(ProblemError):
    status = 403
    slug = "forbidden"
    title = "Forbidden"


class NotFound(ProblemError):
    status = 404
    slug = "not-found"
    title = "Not found"


class MethodNotAllowed(ProblemError):
    status = 405
    slug = "method-not-allowed"
    title = "Method not allowed"


class Conflict(ProblemError):
    status = 409
    slug = "conflict"
    title = "Conflict with the stored state"


class PayloadTooLarge(ProblemError):
    """The request body is over the route's limit."""

    status = 413
    slug = "request-too-large"
    title = "Request body too large"


class InvalidRequest(ProblemError):
    """The path or query parameters do not fit the route (FastAPI's validation); `errors` lists each."""

    status = 422
    slug = "invalid-request"
    title = "Invalid request"


class RequestBodyTimeout(ProblemError):
    """The body arrived too slowly: nothing for SSTS_BODY_IDLE_TIMEOUT_S, or below SSTS_BODY_MIN_RATE_BYTES_S."""

    status = 408
    slug = "request-body-timeout"
    title = "Request body too slow"


class TooManyRequests(ProblemError):
    status = 429
    slug = "too-many-requests"
    title = "Too many requests"


class UnprocessableContent(ProblemError):
    status = 422
    slug = "unprocessable-content"
    title = "Unprocessable content"


class ServiceUnavailable(ProblemError):
    status = 503
    slug = "service-unavailable"
    title = "Service unavailable"


class InternalError(ProblemError):
    pass


# How long a client answered database-busy is told to wait before it tries again.
DATABASE_BUSY_RETRY_AFTER_S = 2


class DatabaseBusy(ServiceUnavailable):
    """Every database connection of this process stayed taken for SSTS_DB_POOL_TIMEOUT_S."""

    slug = "database-busy"
    title = "Database busy"
    headers: ClassVar[dict[str, str]] = {"Retry-After": str(DATABASE_BUSY_RETRY_AFTER_S)}


# The service's own limits and checks, which any route may answer.

# How long a client refused for too many uploads at once is told to wait before it tries again.
UPLOAD_RETRY_AFTER_S = 5


class HostNotAllowed(BadRequest):
    """The Host header names a host that is not in SSTS_ALLOWED_HOSTS."""

    slug = "host-not-allowed"
    title = "Host not allowed"


class UploadTooLarge(PayloadTooLarge):
    """The body is larger than the server's limit for this kind of upload."""

    slug = "upload-too-large"
    title = "Upload too large"


class UploadEmpty(UnprocessableContent):
    """The body (or its multipart `file` field) holds no bytes."""

    slug = "upload-empty"
    title = "Empty upload"


class MultipartInvalid(BadRequest):
    """A multipart/form-data body that cannot be parsed, or without exactly one `file` field."""

    slug = "multipart-invalid"
    title = "Invalid multipart body"


class TooManyUploads(TooManyRequests):
    """The token already has SSTS_MAX_UPLOADS_PER_TOKEN uploads streaming; `Retry-After` says when to retry."""

    slug = "too-many-uploads"
    title = "Too many uploads at once"
    headers: ClassVar[dict[str, str]] = {"Retry-After": str(UPLOAD_RETRY_AFTER_S)}


# What any streamed upload route may answer, besides its own problems (for its OpenAPI responses).
STREAMED_UPLOAD_PROBLEMS: tuple[type[ProblemError], ...] = (
    UploadTooLarge, UploadEmpty, MultipartInvalid, RequestBodyTimeout, TooManyUploads,
)


def problem_body(status: int, slug: str, title: str, detail: str, **extensions: Any) -> dict[str, Any]:
    return {"type": TYPE_PREFIX + slug, "title": title, "status": status, "detail": detail, **extensions}


class ProblemResponse(JSONResponse):
    """JSON in ASCII: a detail may quote what the client sent, a lone surrogate included, which has
    no UTF-8 form; escaped (`\\ud800`), it is still valid JSON and says exactly what was sent."""

    media_type = PROBLEM_MEDIA_TYPE

    def render(self, content: Any) -> bytes:
        return json.dumps(content, ensure_ascii=True, allow_nan=False, separators=(",", ":")).encode("ascii")


def problem_response(error: ProblemError) -> JSONResponse:
    return ProblemResponse(error.to_problem(), status_code=error.status, headers=error.headers or None)


def problem_responses(*errors: type[ProblemError]) -> dict[int | str, dict[str, Any]]:
    """The `responses=` of a route that can raise `errors` (merged by status), for OpenAPI."""
    by_status: dict[int, list[type[ProblemError]]] = {}
    for error in errors:
        by_status.setdefault(error.status, []).append(error)
    responses: dict[int | str, dict[str, Any]] = {}
    for status, group in sorted(by_status.items()):
        lines = [f"`{e.type_uri()}`: {e.title}" + (f" ({_doc_line(e)})" if _doc_line(e) else "") for e in group]
        # Only problem+json (no "model": FastAPI would add an application/json copy); the app
        # registers the Problem schema component (server.app).
        responses[status] = {
            "description": "; ".join(lines),
            "content": {PROBLEM_MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/Problem"}}},
        }
    return responses


def _doc_line(error: type[ProblemError]) -> str:
    doc = error.__doc__
    if not doc or error.__doc__ == ProblemError.__doc__:
        return ""
    return doc.strip().splitlines()[0].rstrip(".")


def install_handlers(app: FastAPI) -> None:
    """Render every error as problem+json: ours, FastAPI's validation, Starlette's HTTP errors, the rest."""

    async def on_problem(request: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, ProblemError)
        return problem_response(exc)

    async def on_validation(request: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, RequestValidationError)
        return problem_response(validation_problem(exc.errors()))

    async def on_http(request: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, StarletteHTTPException)
        headers = dict(exc.headers or {})
        if exc.status_code == 404:
            error: ProblemError = NotFound(
                f"no route {request.url.path}; the API's routes are listed at /docs and /openapi.json"
            )
        elif exc.status_code == 405:
            allowed = _allowed_methods(request) or headers.get("Allow", "")
            headers["Allow"] = allowed
            error = MethodNotAllowed(
                f"{request.method} is not allowed on {request.url.path}" + (f"; use {allowed}" if allowed else "")
            )
        elif exc.status_code == 413:
            error = too_large(request.scope)
        elif exc.status_code == 408:
            error = RequestBodyTimeout(str(exc.detail))
        elif exc.status_code == 400 and isinstance(exc.__cause__, ValueError | RecursionError):
            # FastAPI's own JSON parse makes a json.JSONDecodeError a 422 (`json_invalid`) and the
            # other failures of Python's parser a bare 400: these are invalid JSON for us too.
            error = validation_problem(
                [{"loc": ("body",), "msg": body_error_detail(exc.__cause__), "type": "json_invalid"}]
            )
        else:
            body = problem_body(exc.status_code, f"http-{exc.status_code}", "HTTP error", str(exc.detail))
            return ProblemResponse(body, status_code=exc.status_code, headers=headers)
        response = problem_response(error)
        response.headers.update(headers)
        return response

    async def on_pool_timeout(request: Request, exc: Exception) -> JSONResponse:
        log.warning("no database connection for %s %s: %s", request.method, request.url.path, exc)
        return problem_response(DatabaseBusy(
            f"every database connection of this server stayed in use while this request waited; retry after "
            f"{DATABASE_BUSY_RETRY_AFTER_S} s, or raise SSTS_DB_POOL_SIZE (or add API processes) for this load"
        ))

    async def on_unexpected(request: Request, exc: Exception) -> JSONResponse:
        log.exception("unhandled error on %s %s", request.method, request.url.path, exc_info=exc)
        response = problem_response(
            InternalError("the server failed on this request; it is logged on the server. Retry, or report it.")
        )
        # Sent by Starlette's outermost middleware, past ours: it carries their headers itself. The
        # server closes the connection after an unhandled error; the client learns it here rather than
        # from a reset connection under its next request.
        response.headers.update({**SECURITY_HEADERS, "Content-Security-Policy": API_POLICY, "Connection": "close"})
        response.headers.update(_cors_headers(request))
        return response

    app.add_exception_handler(ProblemError, on_problem)
    app.add_exception_handler(RequestValidationError, on_validation)
    app.add_exception_handler(StarletteHTTPException, on_http)
    app.add_exception_handler(sqlalchemy.exc.TimeoutError, on_pool_timeout)
    app.add_exception_handler(Exception, on_unexpected)


def too_large(scope: Scope) -> PayloadTooLarge:
    """The framework's body limit (FastAPI's `max_body_size`) as our problem, naming the limit."""
    limit = scope.get(MAX_BODY_SIZE_SCOPE_KEY)
    if not isinstance(limit, int):
        return PayloadTooLarge("the request body is over this route's size limit; send a smaller body")
    settings = scope["app"].state.runtime.settings
    names = {settings.max_body_bytes: "SSTS_MAX_BODY_BYTES", settings.max_labelstudio_body_bytes:
             "SSTS_MAX_LABELSTUDIO_BODY_BYTES"}
    setting = f" ({names[limit]})" if limit in names else ""
    return PayloadTooLarge(
        f"the request body is larger than this route's limit of {limit} bytes{setting}; send a smaller body",
        limit_bytes=limit,
    )


def body_error_detail(error: ValueError | RecursionError) -> str:
    """What is wrong with a body that Python's JSON parser refuses without a JSONDecodeError."""
    if isinstance(error, RecursionError):
        return "the JSON body is nested too deep for this server to read; send a flatter document"
    if isinstance(error, UnicodeDecodeError):
        return (
            f"the JSON body is not UTF-8 (byte 0x{error.object[error.start]:02x} at offset {error.start}); "
            "send it encoded as UTF-8"
        )
    if "digits" in str(error):
        return f"the JSON body holds a number of more digits than this server reads ({error}); send a smaller one"
    return f"the JSON body cannot be read ({error}); send valid JSON"


def _cors_headers(request: Request) -> dict[str, str]:
    """The CORS headers CORSMiddleware would have added: a browser hides an answer without them
    from the page, and the labeller would see nothing of the error."""
    origin = request.headers.get("origin")
    runtime = getattr(request.app.state, "runtime", None)
    origins = runtime.settings.cors_origins if runtime is not None else []
    if origin is None or not origins:
        return {}
    if "*" in origins:
        return {"Access-Control-Allow-Origin": "*"}
    return {"Access-Control-Allow-Origin": origin, "Vary": "Origin"} if origin in origins else {}


def _allowed_methods(request: Request) -> str:
    """The methods of every documented route whose path matches (Starlette's Allow names one route's)."""
    methods: set[str] = set()
    for template, item in request.app.openapi().get("paths", {}).items():
        regex, _, _ = compile_path(template)
        if regex.match(request.url.path):
            methods.update(m.upper() for m in item)
    return ", ".join(sorted(methods))


def validation_problem(errors: Sequence[Any]) -> InvalidRequest:
    """FastAPI's list of validation errors as one problem whose detail names each field."""
    items = [
        {"field": _location(e.get("loc", ())), "message": str(e.get("msg", "invalid")), "type": str(e.get("type", ""))}
        for e in errors
    ]
    parts = [f"{i['field']}: {i['message']}" for i in items[:5]]
    if len(items) > 5:
        parts.append(f"and {len(items) - 5} more")
    detail = "; ".join(parts) if parts else "the request does not fit this route"
    return InvalidRequest(detail, errors=items)


def _location(loc: Sequence[Any]) -> str:
    """('body', 'camera', 'fx') -> 'body.camera.fx'; ('query', 'limit') -> 'query.limit'."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "request"
