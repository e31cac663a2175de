"""`Client`: the SSTS service through its REST API (docs/api.md), one namespace per resource."""

from __future__ import annotations

from types import TracebackType
from typing import Any

import httpx

from ._http import Transport
from .corrections import Corrections
from .exports import FrameImages, Masks
from .jobs import Jobs
from .results import Calibrations, Models, Segmentations
from .surgeries import Surgeries

DEFAULT_URL = "http://127.0.0.1:8000"


class Client:
    """A client of one SSTS server.

    >>> with Client("http://127.0.0.1:8000", token) as client:
    ...     surgery = client.surgeries.create("surgery.json")
    ...     client.surgeries.upload_video(surgery.id, "op.mp4")

    Args:
        base_url: the server's address, without the `/v1` part.
        token: an API token (`ssts token create --org NAME`); None sends none (only
            `health()` then answers).
        timeout: seconds to wait to connect and for each answer (uploads wait for theirs
            without limit: the server decodes a video whole before it answers).
        retries: times a GET is sent again when the connection fails or a proxy answers
            502/503/504; other calls are never repeated.
        http_client: an httpx.Client to send through (its own settings apply; it is not closed).

    Every error answer raises `ApiError`; a server that cannot be reached, `ConnectionFailed`.
    """

    def __init__(
        self,
        base_url: str = DEFAULT_URL,
        token: str | None = None,
        *,
        timeout: float = 30.0,
        retries: int = 2,
        http_client: httpx.Client | None = None,
    ) -> None:
        self._transport = Transport(base_url, token, timeout=timeout, retries=retries, http_client=http_client)
        self.surgeries = Surgeries(self._transport)
        self.jobs = Jobs(self._transport)
        self.calibrations = Calibrations(self._transport)
        self.models = Models(self._transport)
        self.segmentations = Segmentations(self._transport)
        self.masks = Masks(self._transport)
        self.frames = FrameImages(self._transport)
        self.corrections = Corrections(self._transport)

    @property
    def base_url(self) -> str:
        return self._transport.base_url

    def health(self) -> dict[str, Any]:
        """`/readyz`: the server's database, storage and queue checks (no token needed)."""
        doc: dict[str, Any] = self._transport.json("GET", "/readyz")
        return doc

    def close(self) -> None:
        self._transport.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Client({self.base_url!r})"
