"""The health checks' problem."""

from __future__ import annotations

from ..errors import ServiceUnavailable


class NotReady(ServiceUnavailable):
    """A dependency of the server (database, storage, queue) does not answer; `checks` says which."""

    slug = "not-ready"
    title = "Not ready"
