"""A CVAT-importable file of a surgery's masks: CVAT for images 1.1 XML, bare or zipped.

CVAT's "CVAT 1.1" importer takes an XML file, or a zip holding `annotations.xml` at its root
(CVAT's docs, "CVAT for images": "Uploaded file: an XML file or a ZIP file"). Import it into a
CVAT task made from the same frames (`frame_NNNNNN.jpg`, 0-based: CVAT matches images by name).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import zipfile
from pathlib import Path

from ._http import atomic_file
from .client import Client
from .exports import Frames

ANNOTATIONS_NAME = "annotations.xml"


def export(
    client: Client,
    surgery_id: str,
    path: str | os.PathLike[str],
    frames: Frames = None,
    segmentation_id: str | None = None,
) -> Path:
    """Write the `cvat` export to `path`: the XML itself, or a zip of `annotations.xml` when
    `path` ends in `.zip`. Atomic: `path` is whole or untouched."""
    out = Path(path)
    if out.suffix.lower() != ".zip":
        return client.masks.download(surgery_id, "cvat", out, frames=frames, segmentation_id=segmentation_id)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".xml.part")
    os.close(fd)
    try:
        xml = client.masks.download(surgery_id, "cvat", tmp, frames=frames, segmentation_id=segmentation_id)
        with atomic_file(out) as f, zipfile.ZipFile(f, "w", compression=zipfile.ZIP_DEFLATED) as archive:
            archive.write(xml, ANNOTATIONS_NAME)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
    return out
