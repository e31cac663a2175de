"""`client.masks` and `client.frames`: a segmentation's masks as pre-annotations, and frame images."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from ._http import Transport

FORMATS = ("png-zip", "coco", "labelstudio", "cvat", "cvat-mask", "cvat-video", "dataset")
Frames = str | Iterable[int] | None


def frames_param(frames: Frames) -> str | None:
    """A `frames=` selection: "0-4", "0,7,14" as given, or a list of 0-based indices."""
    if frames is None or isinstance(frames, str):
        return frames
    return ",".join(str(int(i)) for i in frames)


def frame_set(frames: Frames) -> set[int] | None:
    """A selection read here as the server reads `frames=`: "0-4", "0,7,14", "0-4,9" or a list
    of 0-based indices; None stays None (every frame).

    Raises:
        ValueError: a part that is not a frame index or a range a-b with a <= b.
    """
    if frames is None:
        return None
    if not isinstance(frames, str):
        return {int(i) for i in frames}
    chosen: set[int] = set()
    for part in frames.split(","):
        first, dash, last = part.strip().partition("-")
        if not (first.isdigit() and (not dash or last.isdigit())) or (dash and int(last) < int(first)):
            raise ValueError(f"{part.strip()!r} is not a frame selection; use 'a-b' or '1,5,9' (0-based)")
        chosen.update(range(int(first), int(last if dash else first) + 1))
    return chosen


class Masks:
    def __init__(self, transport: Transport) -> None:
        self._t = transport

    def download(
        self,
        surgery_id: str,
        format: str,
        path: str | os.PathLike[str],
        frames: Frames = None,
        segmentation_id: str | None = None,
        links: str | None = None,
    ) -> Path:
        """Write the masks of the newest segmentation (or `segmentation_id`) to `path`, atomically.

        Args:
            format: one of `FORMATS` (docs/api.md): png-zip (a zip of 0/255 PNGs and frames.json),
                coco (COCO instances JSON), labelstudio (a JSON list of tasks with predictions),
                cvat (CVAT for images 1.1 XML), cvat-mask (CVAT's Segmentation mask 1.1 zip),
                cvat-video (CVAT for video 1.1 XML) or dataset (a zip of the frames as PNGs and
                their label maps, for research code; the largest: the server decodes the video).
            frames: 0-based frames, "a-b", "1,5,9" or a list of indices; None for every segmented frame.
            links: the labelstudio tasks' image URLs: "signed" (the server's default: fetched
                without a token until they expire) or "plain" (they need the token).
        """
        params = _params(format, frames, segmentation_id, links)
        return self._t.download(f"/v1/surgeries/{surgery_id}/masks", path, params=params)

    def labelstudio_tasks(
        self, surgery_id: str, frames: Frames = None, segmentation_id: str | None = None, links: str | None = None
    ) -> list[dict[str, Any]]:
        """The `labelstudio` export, read: one task per frame, with `data` and `predictions`."""
        params = _params("labelstudio", frames, segmentation_id, links)
        tasks: list[dict[str, Any]] = self._t.json("GET", f"/v1/surgeries/{surgery_id}/masks", params=params)
        return tasks


def _params(format: str, frames: Frames, segmentation_id: str | None, links: str | None) -> dict[str, str | None]:
    return {"format": format, "frames": frames_param(frames), "segmentation_id": segmentation_id, "links": links}


class FrameImages:
    def __init__(self, transport: Transport) -> None:
        self._t = transport

    def download(self, surgery_id: str, n: int, path: str | os.PathLike[str]) -> Path:
        """Write frame `n` (0-based) of the surgery's video to `path` as JPEG, atomically."""
        return self._t.download(f"/v1/surgeries/{surgery_id}/frames/{int(n)}.jpg", path)

    def download_all(self, surgery_id: str, path: str | os.PathLike[str], frames: Frames = None) -> Path:
        """Write a zip of the video's frames as JPEGs (`frame_NNNNNN.jpg`, 0-based) to `path`,
        atomically. `frames`: "a-b", "1,5,9" or a list of indices; None for every frame."""
        return self._t.download(
            f"/v1/surgeries/{surgery_id}/frames.zip", path, params={"frames": frames_param(frames)}
        )

    def link(self, surgery_id: str, n: int) -> dict[str, Any]:
        """Signed links to frame `n`'s JPEG and mask, readable without a token until they expire:
        `{"image", "mask", "expires", "expires_at"}`."""
        doc: dict[str, Any] = self._t.json("POST", f"/v1/surgeries/{surgery_id}/frames/{int(n)}/link")
        return doc

    def download_mask(
        self, surgery_id: str, n: int, path: str | os.PathLike[str], segmentation_id: str | None = None
    ) -> Path:
        """Write frame `n`'s mask PNG (of the newest segmentation, or `segmentation_id`) to `path`."""
        return self._t.download(
            f"/v1/surgeries/{surgery_id}/frames/{int(n)}/mask.png", path, params={"segmentation_id": segmentation_id}
        )
