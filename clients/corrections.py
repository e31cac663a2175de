"""`client.corrections`: masks that labellers fixed in Label Studio or CVAT, sent back to the
server; what it holds of them; the frames worth correcting next."""

from __future__ import annotations

import builtins
import os
from collections.abc import Mapping
from pathlib import Path

from ._http import Transport
from .models import Correction, CorrectionsStored, SuggestedFrame

# The server keeps at most this much of a correction's `source`.
SOURCE_CHARS = 100

# The files `put` takes, by the `format=` the server reads them with (docs/api.md):
# coco (COCO instances JSON), labelstudio (Label Studio's JSON export: a list of tasks),
# cvat (CVAT for images 1.1: annotations.xml, or the zip CVAT exports holding it),
# cvat-mask (CVAT's Segmentation mask 1.1 zip), png-zip (a zip of index PNGs).
FORMATS = ("coco", "labelstudio", "cvat", "cvat-mask", "png-zip")
_JSON_FORMATS = frozenset({"coco", "labelstudio"})
_ZIP_MAGIC = b"PK\x03\x04"

Labels = Mapping[str, str]


class Corrections:
    def __init__(self, transport: Transport) -> None:
        self._t = transport

    def put(
        self,
        surgery_id: str,
        data: bytes | str | os.PathLike[str],
        format: str,
        labels: Labels | None = None,
        source: str | None = None,
    ) -> CorrectionsStored:
        """Send a labelling tool's export of corrected masks: the file's bytes, or its path
        (streamed from disk). The server stores each frame it matches as a new version of that
        frame's correction, or refuses the whole file (ApiError 422: entries that matched no
        frame, labels it does not know, masks of the wrong size) and stores nothing.

        Args:
            format: one of `FORMATS`.
            labels: the tool's label of each arm where they are not the arms' names,
                `{"Needle driver": "left"}` (tool label -> arm).
            source: where the corrections came from, kept with them (e.g. the project's URL;
                at most `SOURCE_CHARS` characters).

        Raises:
            ValueError: an unknown format, or a label or arm whose name has "," or ":".
        """
        if format not in FORMATS:
            raise ValueError(f"unknown corrections format {format!r}; use one of {', '.join(FORMATS)}")
        params = {"format": format, "labels": labels_param(labels), "source": source}
        doc = self._t.put_body(
            f"/v1/surgeries/{surgery_id}/corrections", data, _content_type(format, data), params=params
        )
        return CorrectionsStored.from_json(doc)

    def list(self, surgery_id: str) -> list[Correction]:
        """The surgery's corrected frames, the newest version of each, in frame order."""
        doc = self._t.json("GET", f"/v1/surgeries/{surgery_id}/corrections")
        return sorted((Correction.from_json(item) for item in doc["items"]), key=lambda c: c.frame)

    def mask(self, surgery_id: str, frame: int) -> bytes:
        """Frame `frame`'s corrected label map as PNG bytes: 0 background, i + 1 where arm i is."""
        return self._t.request("GET", f"/v1/surgeries/{surgery_id}/corrections/{int(frame)}/mask.png").content

    def delete(self, surgery_id: str, frame: int) -> None:
        """Forget frame `frame`'s correction, every version of it."""
        self._t.request("DELETE", f"/v1/surgeries/{surgery_id}/corrections/{int(frame)}")

    def suggested(self, surgery_id: str, count: int = 10) -> builtins.list[SuggestedFrame]:
        """The `count` frames whose correction would help the model most, most useful first, as
        judged on the newest segmentation (each frame's `segmentation_id` names it)."""
        doc = self._t.json("GET", f"/v1/surgeries/{surgery_id}/suggested-frames", params={"count": int(count)})
        segmentation_id = str(doc.get("segmentation_id") or "")
        return [SuggestedFrame.from_json(item, segmentation_id) for item in doc["items"]]


def labels_param(labels: Labels | None) -> str | None:
    """The `labels=` parameter, `label:arm,label:arm`, of a tool label -> arm mapping."""
    if not labels:
        return None
    for name in (*labels.keys(), *labels.values()):
        if "," in name or ":" in name or not name.strip():
            raise ValueError(f"the label or arm {name!r} cannot be sent: names must be non-empty, without ',' or ':'")
    return ",".join(f"{label}:{arm}" for label, arm in labels.items())


def parse_labels(text: str) -> dict[str, str]:
    """`"Needle driver:left,Grasper:right"` as `{"Needle driver": "left", "Grasper": "right"}`.

    Raises:
        ValueError: a pair that is not `label:arm`, or a label given twice.
    """
    labels: dict[str, str] = {}
    for pair in text.split(","):
        label, sep, arm = pair.partition(":")
        label, arm = label.strip(), arm.strip()
        if not sep or not label or not arm or ":" in arm:
            raise ValueError(f"{pair.strip()!r} is not LABEL:ARM; e.g. 'Needle driver:left,Grasper:right'")
        if label in labels:
            raise ValueError(f"the label {label!r} is given twice")
        labels[label] = arm
    return labels


def _content_type(format: str, data: bytes | str | os.PathLike[str]) -> str:
    if format in _JSON_FORMATS:
        return "application/json"
    if format != "cvat":
        return "application/zip"
    # CVAT for images 1.1 comes as annotations.xml or as the zip CVAT exports it in.
    if isinstance(data, bytes):
        head = data[:4]
    else:
        with Path(data).open("rb") as f:
            head = f.read(4)
    return "application/zip" if head == _ZIP_MAGIC else "application/xml"
