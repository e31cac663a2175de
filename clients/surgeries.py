"""`client.surgeries`: create, read, list and delete surgeries; upload their video and joint log."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from ._http import Transport
from .models import Surgery, Upload

Description = Mapping[str, Any] | str | os.PathLike[str]


class Surgeries:
    def __init__(self, transport: Transport) -> None:
        self._t = transport

    def create(self, description: Description) -> Surgery:
        """Create a surgery from its description (docs/surgery-format.md): a dict, or the path
        of its JSON file (sent as it is, so the server's messages point into the file)."""
        if isinstance(description, Mapping):
            body = json.dumps(description).encode()
        else:
            path = Path(description)
            if not path.is_file():
                raise FileNotFoundError(f"no surgery description file {path}")
            body = path.read_bytes()  # at most 1 MiB, the server's limit
        doc = self._t.json("POST", "/v1/surgeries", content=body, headers={"Content-Type": "application/json"})
        if isinstance(description, Mapping):
            posted: dict[str, Any] | None = dict(description)
        else:
            try:
                posted = json.loads(body)
            except ValueError:  # pragma: no cover - the server accepted it, so it is JSON
                posted = None
        return Surgery.from_json({**doc, "description": posted, "video": None, "joints": None})

    def get(self, surgery_id: str) -> Surgery:
        return Surgery.from_json(self._t.json("GET", f"/v1/surgeries/{surgery_id}"))

    def list(self, *, page_size: int = 100) -> Iterator[Surgery]:
        """Every surgery of the token's organisation, newest first, fetched a page at a time."""
        offset = 0
        while True:
            page = self._t.json("GET", "/v1/surgeries", params={"limit": page_size, "offset": offset})
            items = page["items"]
            for item in items:
                yield Surgery.from_json(item)
            offset += len(items)
            if not items or offset >= int(page["total"]):
                return

    def update(self, surgery_id: str, *, auto_retrain_after: int | None) -> Surgery:
        """Change the surgery's settings: `auto_retrain_after`, the number of new corrections
        after which the server queues a retrain by itself (None: never)."""
        doc = self._t.json("PATCH", f"/v1/surgeries/{surgery_id}", json={"auto_retrain_after": auto_retrain_after})
        return Surgery.from_json(doc)

    def delete(self, surgery_id: str) -> None:
        """Delete the surgery and everything it owns (uploads, jobs, results)."""
        self._t.request("DELETE", f"/v1/surgeries/{surgery_id}")

    def upload_video(self, surgery_id: str, path: str | os.PathLike[str], *, fps: float | None = None) -> Upload:
        """Upload (or replace) the surgery's video, streamed from disk; the server decodes it
        whole before it answers, and refuses it with an ApiError saying why.

        `path` may also be a zip or tar of numbered PNG/JPEG frames, which the server turns
        into a lossless video, frame i at i / `fps` seconds (the server's default 25 when
        None; `fps` with a real video is refused)."""
        params = {"fps": fps} if fps is not None else None
        return Upload.from_json(self._t.upload(f"/v1/surgeries/{surgery_id}/video", path, params=params))

    def upload_joints(self, surgery_id: str, path: str | os.PathLike[str]) -> Upload:
        """Upload (or replace) the surgery's joint log CSV, streamed from disk."""
        return Upload.from_json(self._t.upload(f"/v1/surgeries/{surgery_id}/joints", path))

    def delete_video(self, surgery_id: str) -> None:
        self._t.request("DELETE", f"/v1/surgeries/{surgery_id}/video")

    def delete_joints(self, surgery_id: str) -> None:
        self._t.request("DELETE", f"/v1/surgeries/{surgery_id}/joints")
