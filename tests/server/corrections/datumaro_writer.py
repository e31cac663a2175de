"""Writes known label maps with datumaro, the dataset library CVAT's exporters are built on.

Run with the Python of `.venv-datumaro` (scripts/setup.sh --test), which has datumaro and none of
the project: `python datumaro_writer.py IN.npz OUT`. IN.npz holds `labels_N`, frame N's label map
(0 background, i + 1 arm i), `arms`, the arms' names as JSON, and `polygon`, x, y, x, y, ...
in pixels. OUT receives:

- `cvat/`: datumaro's `cvat` export (CVAT for images 1.1), each arm's pixels one `<mask>`, and
  `polygon` a `<polygon>` of the last arm on the first frame, drawn over the masks;
- `voc/`: datumaro's `voc_segmentation` export (what CVAT's Segmentation mask 1.1 is), its labels
  given the colours `COLORS` (written to labelmap.txt);
- `voc_palette/`: the same without colours: labelmap.txt names the labels only, and the PNGs
  take the PASCAL VOC palette by label index, background first.

Items are named `frame_NNNNNN`, as CVAT names a video task's frames.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from datumaro.components.annotation import AnnotationType, LabelCategories, Mask, MaskCategories, Polygon
from datumaro.components.dataset import Dataset
from datumaro.components.dataset_base import DatasetItem
from datumaro.components.media import Image

COLORS = [(0, 0, 0), (200, 10, 10), (10, 200, 30), (40, 40, 250)]


def items(maps: dict[int, np.ndarray], arms: list[str], *, offset: int, polygon: list[float] | None,
          ) -> list[DatasetItem]:
    out = []
    first = min(maps)
    for frame, labels in sorted(maps.items()):
        annotations: list[object] = [
            Mask(labels == value, label=value - 1 + offset, id=value, z_order=0)
            for value in range(1, len(arms) + 1)
            if (labels == value).any()
        ]
        if polygon is not None and frame == first:
            annotations.append(Polygon(polygon, label=len(arms) - 1 + offset, id=99, z_order=1))
        height, width = labels.shape
        out.append(DatasetItem(
            id=f"frame_{frame:06d}", subset="default", annotations=annotations,
            media=Image.from_numpy(np.zeros((height, width, 3), np.uint8)),
        ))
    return out


def main(source: Path, out: Path) -> None:
    with np.load(source) as arrays:
        arms: list[str] = json.loads(str(arrays["arms"]))
        polygon = [float(v) for v in arrays["polygon"]]
        maps = {int(k.split("_")[1]): arrays[k] for k in arrays.files if k.startswith("labels_")}
    cvat = Dataset.from_iterable(items(maps, arms, offset=0, polygon=polygon), categories=arms)
    cvat.export(str(out / "cvat"), "cvat", save_media=False)
    names = ["background", *arms]
    colored = Dataset.from_iterable(items(maps, arms, offset=1, polygon=None), categories={
        AnnotationType.label: LabelCategories.from_iterable(names),
        AnnotationType.mask: MaskCategories({i: COLORS[i] for i in range(len(names))}),
    })
    colored.export(str(out / "voc"), "voc_segmentation", save_media=False, label_map="source")
    plain = Dataset.from_iterable(items(maps, arms, offset=0, polygon=None), categories=arms)
    plain.export(str(out / "voc_palette"), "voc_segmentation", save_media=False)


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
