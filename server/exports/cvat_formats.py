"""CVAT's "Segmentation mask 1.1" and "CVAT for video 1.1", as CVAT's own importers read them
(`cvat/apps/dataset_manager/formats/mask.py` and `cvat.py`).

Segmentation mask 1.1 is PASCAL VOC segmentation, read by datumaro's `voc` importer:
`labelmap.txt` (`name:r,g,b:parts:actions`, background first), `ImageSets/Segmentation/default.txt`
(the frame names), and per frame `SegmentationClass/<name>.png` (each pixel the colour of its
label) and `SegmentationObject/<name>.png` (each pixel the colour of its instance, colours of the
VOC palette by instance id). Each arm is one instance, its id the arm's label value, so both
PNGs hold the same colours. CVAT matches a name `frame_NNNNNN` to its video task's frame.

CVAT for video 1.1: CVAT keeps no mask tracks. Its exporter writes each mask as a track of its
own, the mask on its frame and a copy marked `outside` on the next, and its importer keeps the
first shape of a mask track only. So one track per arm and frame, as CVAT writes them: a track
per arm holding a mask per frame would lose all but its first frame on import.
"""

from __future__ import annotations

import io
import uuid
import xml.etree.ElementTree as ET
import zipfile

import numpy as np

from ssts_engine import io as engine_io

from .archives import zip_info
from .encodings import CvatRle
from .labels import frame_name, label_ids, label_map, paint, voc_color
from .store import SegmentationEncodings

LABELMAP_HEADER = "# label:color_rgb:parts:actions"
SUBSET = "default"  # datumaro's and CVAT's default subset


def cvat_mask_zip(enc: SegmentationEncodings, frames: list[int]) -> bytes:
    """The Segmentation mask 1.1 zip of `frames`; a frame without a mask gets all-background PNGs."""
    ids = label_ids(enc)
    colors = np.array([voc_color(value) for value in ids], dtype=np.uint8)
    lines = [LABELMAP_HEADER] + [f"{name}:{','.join(map(str, colors[value]))}::" for value, name in ids.items()]
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_STORED) as archive:  # PNGs are compressed
        archive.writestr(zip_info("labelmap.txt"), "\n".join(lines) + "\n")
        names = "".join(frame_name(i) + "\n" for i in frames)
        archive.writestr(zip_info(f"ImageSets/Segmentation/{SUBSET}.txt"), names)
        for i in frames:
            png = engine_io.encode_png(paint(label_map(enc, i), colors))
            archive.writestr(zip_info(f"SegmentationClass/{frame_name(i)}.png"), png)
            archive.writestr(zip_info(f"SegmentationObject/{frame_name(i)}.png"), png)
    return buffer.getvalue()


def cvat_video_xml(enc: SegmentationEncodings, frames: list[int], surgery_id: uuid.UUID, frame_count: int) -> bytes:
    """The CVAT for video 1.1 XML of `frames`, for a video task of the whole video (its frames
    0 to `frame_count` - 1)."""
    root = ET.Element("annotations")
    ET.SubElement(root, "version").text = "1.1"
    _video_meta(ET.SubElement(root, "meta"), enc, frames, surgery_id, frame_count)
    track_id = 0
    for i in frames:
        for name, part in zip(enc.labels, enc.frames[i].parts, strict=True):
            if part.cvat is None:
                continue
            track = ET.SubElement(root, "track", {"id": str(track_id), "label": name, "source": "auto"})
            _mask(track, i, part.cvat, outside=False)
            if i + 1 < frame_count:
                _mask(track, i + 1, part.cvat, outside=True)  # where the track ends
            track_id += 1
    return bytes(ET.tostring(root, encoding="utf-8", xml_declaration=True))


def _video_meta(
    meta: ET.Element, enc: SegmentationEncodings, frames: list[int], surgery_id: uuid.UUID, frame_count: int
) -> None:
    task = ET.SubElement(meta, "task")
    for tag, text in (
        ("name", f"surgery {surgery_id} segmentation v{enc.version}"),
        ("size", str(frame_count)),
        ("mode", "interpolation"),
        ("overlap", "0"),
        ("subset", SUBSET),
        ("start_frame", "0"),
        ("stop_frame", str(frame_count - 1)),
        ("frame_filter", ""),
    ):
        ET.SubElement(task, tag).text = text
    labels = ET.SubElement(task, "labels")
    for value, name in enumerate(enc.labels, start=1):
        label = ET.SubElement(labels, "label")
        ET.SubElement(label, "name").text = name
        ET.SubElement(label, "color").text = "#{:02x}{:02x}{:02x}".format(*voc_color(value))
        ET.SubElement(label, "type").text = "mask"
        ET.SubElement(label, "attributes")
    size = ET.SubElement(task, "original_size")
    ET.SubElement(size, "width").text = str(enc.width)
    ET.SubElement(size, "height").text = str(enc.height)
    # The frame index -> timestamp mapping, as in the cvat export (CVAT's importer skips it).
    mapping = ET.SubElement(meta, "ssts_frames", {"numbering": "0-based", "surgery": str(surgery_id)})
    for i in frames:
        ET.SubElement(
            mapping, "frame", {"id": str(i), "name": frame_name(i), "timestamp_s": repr(enc.frames[i].timestamp_s)}
        )


def _mask(track: ET.Element, frame: int, rle: CvatRle, *, outside: bool) -> None:
    ET.SubElement(track, "mask", {
        "frame": str(frame), "keyframe": "1", "outside": "1" if outside else "0", "occluded": "0",
        "rle": ", ".join(str(c) for c in rle.counts),
        "left": str(rle.left), "top": str(rle.top), "width": str(rle.width), "height": str(rle.height),
        "z_order": "0",
    })
