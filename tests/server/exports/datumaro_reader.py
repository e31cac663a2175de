"""Reads one of our exports with datumaro, the dataset library CVAT's importers are built on.

Run with the Python of `.venv-datumaro` (scripts/setup.sh --test), which has datumaro and none of the
project: `python datumaro_reader.py KIND EXPORT OUT.npz`. KIND is one of `cvat-mask` (read as
datumaro's `voc_segmentation`: CVAT's "Segmentation mask 1.1" importer reads it with its own
datumaro's `voc`, which in datumaro 1.x takes only the `Main` task's lists), `cvat` and
`cvat-video` (datumaro's `cvat`), `coco` (datumaro's `coco_instances`). The export is laid out
as the importer wants it (datumaro's `cvat` and `coco` importers want an image file per image
name: empty files do, the sizes are in the annotations), imported, and every mask annotation
written to OUT.npz: `mask_K` the K-th mask (bool, H x W), and `manifest` a JSON object:
`masks` lists `{"item", "label", "attributes"}` per mask, in the same order, `labels` the
dataset's label names and `items` its item ids. COCO's boxes are left out (datumaro reads
one beside each mask).
"""

from __future__ import annotations

import json
import sys
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
from datumaro.components.annotation import AnnotationType, Bbox, Mask
from datumaro.components.dataset import Dataset

FORMATS = {"cvat-mask": "voc_segmentation", "cvat": "cvat", "cvat-video": "cvat", "coco": "coco_instances"}


def lay_out(kind: str, export: Path, root: Path) -> None:
    """The export as the importer's folder."""
    if kind == "cvat-mask":
        with zipfile.ZipFile(export) as archive:
            archive.extractall(root)
    elif kind in ("cvat", "cvat-video"):
        (root / "annotations.xml").write_bytes(export.read_bytes())
        images = root / "images"
        images.mkdir()
        for image in ET.parse(export).getroot().iter("image"):
            (images / image.get("name", "")).touch()
    else:
        (root / "annotations").mkdir()
        (root / "annotations" / "instances_default.json").write_bytes(export.read_bytes())
        images = root / "images" / "default"
        images.mkdir(parents=True)
        for image in json.loads(export.read_text())["images"]:
            (images / image["file_name"]).touch()


def main(kind: str, export: Path, out: Path) -> None:
    with tempfile.TemporaryDirectory() as folder:
        root = Path(folder)
        lay_out(kind, export, root)
        dataset = Dataset.import_from(str(root), FORMATS[kind])
        labels = [label.name for label in dataset.categories()[AnnotationType.label]]
        arrays: dict[str, np.ndarray] = {}
        manifest = []
        items = []
        for item in dataset:
            items.append(item.id)
            for ann in item.annotations:
                if kind == "coco" and isinstance(ann, Bbox):
                    continue
                if not isinstance(ann, Mask):
                    raise SystemExit(f"{item.id}: a {type(ann).__name__}, not a mask")
                arrays[f"mask_{len(manifest)}"] = np.asarray(ann.image).astype(bool)
                attributes = {k: v for k, v in ann.attributes.items() if isinstance(v, bool | int | float | str)}
                manifest.append({"item": item.id, "label": labels[ann.label], "attributes": attributes})
        doc = {"labels": labels, "items": items, "masks": manifest}
        np.savez_compressed(out, manifest=np.array(json.dumps(doc)), **arrays)


if __name__ == "__main__":
    main(sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3]))
