"""The rules of the exports: which segmentation and frames, the per-frame encodings, the formats.

Performance: a segmentation never changes once saved (a re-run of its job makes a new row
with a new id), so its per-frame encodings (the 0/255 PNG bytes, COCO, Label Studio and CVAT
RLEs, the frame's score and timestamp) are computed once per process and kept in a small LRU
cache keyed by the segmentation's id (`EncodingCache`); the rendered export bodies are cached
too, keyed by (segmentation, format, frames, base URL). A request after the first for a
segmentation decodes no PNG: it assembles (or returns) the body from the cache. The one format
that carries the video's frames (`dataset`, hundreds of MB) is written to a staging file per
request instead, never cached (`FORMATS`).
"""

from __future__ import annotations

import dataclasses
import gzip
import io as _io
import json
import threading
import uuid
import xml.etree.ElementTree as ET
import zipfile
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Engine
from sqlalchemy.orm import Session

from ssts_engine import SstsError, io
from ssts_engine.frames import parse_frame_selection

from ..auth.links import SignedLinks
from ..auth.service import check_not_revoked, hash_token, unknown_token
from ..calibrations.models import Calibration
from ..db import references
from ..db.engine import SessionFactory, on_rollback, transaction
from ..errors import ProblemError
from ..segmentations.errors import SegmentationNotFound
from ..segmentations.models import Segmentation
from ..segmentations.repository import SegmentationRepository
from ..storage import StagedObject, Storage
from ..surgeries import models as surgery_models
from ..surgeries.service import frame_timestamps, surgery_not_found
from ..trained_models.models import TrainedModel
from . import store
from .archives import zip_info
from .cvat_formats import cvat_mask_zip, cvat_video_xml
from .dataset import write_dataset
from .errors import (
    ExportFormatUnknown,
    FrameSelectionInvalid,
    FramesNotSegmented,
    NoSegmentation,
    video_missing,
)
from .labels import frame_name, index_width
from .repository import ExportRepository, ExportSource
from .store import FrameEncoding, SegmentationEncodings

# Label Studio: the names of the labelling config's tags (docs/api.md gives the config).
LS_FROM_NAME = "tool"
LS_TO_NAME = "image"
TOOL_LABEL = "tool"  # the one category of a binary segmentation (saved before arms were told apart)
ARM_LABELS = "arms"  # a segmentation's encoding: mask PNGs hold 0 background, i + 1 for arm i
PNG_ZIP_DIGITS = 5  # png-zip's names: at least 5 digits, more when the video has more frames


@dataclass(frozen=True)
class Rendering:
    """What an export body is made of."""

    enc: SegmentationEncodings
    frames: list[int]  # 0-based, ascending
    surgery_id: uuid.UUID
    base_url: str
    links: SignedLinks | None
    frame_count: int  # the video's (file names and CVAT's task span it)


@dataclass(frozen=True)
class ExportFormat:
    """A `format=` of GET .../masks. `render`: the body, cached (with its gzip form) by
    `render`; None for the one format too large for the cache, which `write_dataset_file`
    writes to a staging file per request and which needs the video."""

    media_type: str
    file_name: str
    render: Callable[[Rendering], bytes] | None


class EncodingCache:
    """A thread-safe LRU of segmentations' encodings and of rendered export bodies."""

    def __init__(self, segmentations: int = 16, bodies: int = 64) -> None:
        self._lock = threading.Lock()
        self._encodings: OrderedDict[uuid.UUID, SegmentationEncodings] = OrderedDict()
        self._bodies: OrderedDict[tuple[Any, ...], bytes] = OrderedDict()
        self._building: dict[uuid.UUID, threading.Lock] = {}
        self._max_encodings = segmentations
        self._max_bodies = bodies

    def encodings(self, key: uuid.UUID, build: Callable[[], SegmentationEncodings]) -> SegmentationEncodings:
        """The cached encodings of `key`, built once: concurrent first requests wait for one build."""
        with self._lock:
            found = self._encodings.get(key)
            if found is not None:
                self._encodings.move_to_end(key)
                return found
            building = self._building.setdefault(key, threading.Lock())
        with building:
            with self._lock:
                found = self._encodings.get(key)
            if found is not None:
                return found
            built = build()
            with self._lock:
                self._encodings[key] = built
                self._building.pop(key, None)
                while len(self._encodings) > self._max_encodings:
                    self._encodings.popitem(last=False)
        return built

    def body(self, key: tuple[Any, ...], build: Callable[[], bytes]) -> bytes:
        with self._lock:
            found = self._bodies.get(key)
            if found is not None:
                self._bodies.move_to_end(key)
                return found
        built = build()
        with self._lock:
            self._bodies[key] = built
            while len(self._bodies) > self._max_bodies:
                self._bodies.popitem(last=False)
        return built


CACHE = EncodingCache()
FRAME_CACHE = EncodingCache(segmentations=0, bodies=256)  # JPEG frames, by (video key, index)


def latest_segmentation(
    session: Session, surgery: surgery_models.Surgery, segmentation_id: uuid.UUID | None
) -> Segmentation:
    """The segmentation asked for, or the newest; NoSegmentation when there is none. One query,
    without its mask rows: the exports read the frames from the (cached) encodings."""
    found = SegmentationRepository(session).find(surgery.id, segmentation_id)
    if found is None:
        raise segmentation_missing(surgery.id, segmentation_id)
    return found


def segmentation_missing(surgery_id: uuid.UUID, segmentation_id: uuid.UUID | None) -> ProblemError:
    """The error for a surgery without the segmentation asked for (None: without any)."""
    if segmentation_id is not None:
        return SegmentationNotFound(f"surgery {surgery_id} has no segmentation {segmentation_id}")
    return NoSegmentation(
        f"surgery {surgery_id} has no segmentation yet: run a segment job first "
        f"(POST /v1/surgeries/{surgery_id}/jobs with {{\"kind\": \"segment\"}} or \"pipeline\")"
    )


def accepts_gzip(accept_encoding: str | None) -> bool:
    """Whether an Accept-Encoding header (RFC 9110 §12.5.3) accepts gzip: named, or `*`, with a
    q-value above 0 (an explicit `gzip;q=0` refuses it even beside `*`)."""
    quality: dict[str, float] = {}
    for item in (accept_encoding or "").split(","):
        coding, _, params = item.partition(";")
        q = 1.0
        name, _, value = params.strip().partition("=")
        if name.strip().lower() == "q":
            try:
                q = float(value)
            except ValueError:
                q = 0.0
        quality[coding.strip().lower()] = q
    return quality.get("gzip", quality.get("x-gzip", quality.get("*", 0.0))) > 0


def check_format(fmt: str) -> str:
    if fmt not in FORMATS:
        raise ExportFormatUnknown(f"unknown format {fmt!r}; expected one of {', '.join(FORMATS)}", field="format")
    return fmt


def parse_selection(frames: str, frame_count: int) -> list[int]:
    """The 0-based frames of a `frames=` selection of a video of `frame_count` frames, ascending."""
    try:
        wanted = parse_frame_selection(frames, frame_count)
    except SstsError as exc:
        raise FrameSelectionInvalid(
            f"frames={frames!r}: {exc}; give an 'a-b' range or a comma-separated list of 0-based "
            f"indices within 0-{frame_count - 1}",
            field="frames",
        ) from exc
    if not wanted:
        raise FrameSelectionInvalid(f"frames={frames!r} selects no frame", field="frames")
    return sorted(set(wanted))


def select_frames(frames: str | None, segmented: Sequence[int], frame_count: int) -> list[int]:
    """The 0-based frames an export covers: all segmented ones when `frames` is None."""
    if frames is None:
        return sorted(segmented)
    wanted = parse_selection(frames, frame_count)
    missing = sorted(set(wanted) - set(segmented))
    if missing:
        shown = ", ".join(str(i) for i in missing[:20]) + (", ..." if len(missing) > 20 else "")
        raise FramesNotSegmented(
            f"frames {shown} are not in the segmentation (it has {len(segmented)} frames); segment them "
            "with a segment job whose params.frames include them, or choose segmented frames",
            missing=missing,
        )
    return wanted


def export_source(
    engine: Engine, token: str, surgery_id: uuid.UUID, segmentation_id: uuid.UUID | None
) -> ExportSource:
    """The export request's row, after its token check (the same errors as `authenticate`)."""
    with engine.connect() as connection:
        source = ExportRepository(connection).source(hash_token(token), surgery_id, segmentation_id)
    if source is None:
        raise unknown_token()
    check_not_revoked(source.token_prefix, source.token_revoked_at)
    return source


def source_encodings(
    sessions: SessionFactory, storage: Storage, source: ExportSource, surgery_id: uuid.UUID,
    segmentation_id: uuid.UUID | None,
) -> SegmentationEncodings:
    """The encodings of the source's segmentation (SurgeryNotFound, NoSegmentation or
    SegmentationNotFound as `get_surgery` and `latest_segmentation` raise them). Only a process
    that has not cached them yet opens a session, to load or encode them."""
    if source.surgery_id is None:
        raise surgery_not_found(surgery_id, source.organisation_name)
    if source.segmentation_id is None:
        raise segmentation_missing(surgery_id, segmentation_id)
    found = source.segmentation_id

    def build() -> SegmentationEncodings:
        with transaction(sessions) as session:
            segmentation = session.get(Segmentation, found)
            surgery = session.get(surgery_models.Surgery, surgery_id)
            if segmentation is None or surgery is None:  # deleted since the source's query
                raise segmentation_missing(surgery_id, segmentation_id)
            return _stored_or_encode(session, storage, segmentation, surgery.upload("video"))

    return CACHE.encodings(found, build)


def encodings_of(
    session: Session, storage: Storage, segmentation: Segmentation, video: surgery_models.Upload | None
) -> SegmentationEncodings:
    """The segmentation's per-frame encodings: from this process's cache, else from their stored
    file, else computed from the mask PNGs once and stored (for segmentations saved before)."""
    return CACHE.encodings(segmentation.id, lambda: _stored_or_encode(session, storage, segmentation, video))


def calibration_quality(session: Session, segmentation: Segmentation) -> dict[str, Any] | None:
    """The verdict on the calibration whose labels trained the segmentation's model, as the
    exports' metadata gives it; None when there is none (no model, no calibration, not judged)."""
    model = session.get(TrainedModel, segmentation.model_id) if segmentation.model_id is not None else None
    calibration = session.get(Calibration, model.calibration_id) if model and model.calibration_id else None
    if calibration is None or calibration.quality is None:
        return None
    return {
        "calibration_id": str(calibration.id),
        "version": calibration.version,
        "verdict": calibration.quality.get("verdict"),
        "reasons": list(calibration.quality.get("reasons", [])),
    }


def _stored_or_encode(
    session: Session, storage: Storage, segmentation: Segmentation, video: surgery_models.Upload | None
) -> SegmentationEncodings:
    encodings = _stored_or_encoded(session, storage, segmentation, video)
    return dataclasses.replace(encodings, calibration_quality=calibration_quality(session, segmentation))


def _stored_or_encoded(
    session: Session, storage: Storage, segmentation: Segmentation, video: surgery_models.Upload | None
) -> SegmentationEncodings:
    key = segmentation.encodings_key
    if key is not None and storage.exists(key):
        loaded = store.load(storage.read_bytes(key), segmentation.id, segmentation.version, segmentation.model_id)
        if loaded is not None:
            return loaded
    surgery = session.get(surgery_models.Surgery, segmentation.surgery_id)
    arm_names = tuple(str(arm["name"]) for arm in surgery.description["robot"]["arms"]) if surgery else ()
    encodings = _encode(storage, segmentation, video, arm_names)
    staged = storage.stage()
    try:
        staged.write(store.dump(list(encodings.frames.values()), encodings.width, encodings.height, encodings.labels))
        stored, created = staged.commit()
    finally:
        staged.discard()
    if created:
        on_rollback(session, lambda: storage.delete(stored.key))
    old = segmentation.encodings_key
    segmentation.encodings_key = stored.key
    if old and old != stored.key:
        references.release(session, storage, {old})
    return encodings


def _encode(
    storage: Storage, segmentation: Segmentation, video: surgery_models.Upload | None, arm_names: tuple[str, ...]
) -> SegmentationEncodings:
    timestamps = frame_timestamps(storage, video) if video is not None and video.timestamps_key else None
    fps = float(video.info.get("fps", 0) or 0) if video is not None else 0.0
    labels = arm_names if segmentation.encoding == ARM_LABELS else (TOOL_LABEL,)
    frames: dict[int, FrameEncoding] = {}
    height = width = 0
    for row in segmentation.masks:
        stored = storage.read_bytes(row.storage_key)
        image = io.decode_png(stored)
        height, width = image.shape
        if segmentation.encoding == ARM_LABELS:  # 0 background, i + 1 arm i
            parts = [image == i + 1 for i in range(len(labels))]
            png = io.encode_mask_png(image)
        else:
            parts, png = [image != 0], stored
        if timestamps is not None and row.frame_index < timestamps.size:
            t = float(timestamps[row.frame_index])
        else:
            t = row.frame_index / fps if fps else float(row.frame_index)
        frames[row.frame_index] = store.encode_frame(row.frame_index, png, parts, row.score, t)
    return SegmentationEncodings(
        segmentation_id=segmentation.id,
        version=segmentation.version,
        model_id=segmentation.model_id,
        width=width,
        height=height,
        labels=labels,
        frames=frames,
    )


def render(fmt: str, rendering: Rendering, *, gzipped: bool = False) -> bytes:
    """The export body of a format with a `render`; cached per (segmentation, format, frames,
    the video's frame count, and for labelstudio the base URL and links). `links`: sign the
    labelstudio image URLs (their expiry is rounded, so bodies of one hour share a key).
    `gzipped`: the body gzip-compressed, also cached, so a client that accepts gzip costs the
    server no compression and moves 1.8 (png-zip) to 5 (labelstudio) times fewer bytes."""
    r = rendering
    key: tuple[Any, ...] = (r.enc.segmentation_id, fmt, tuple(r.frames), r.frame_count)
    key += (r.base_url, r.links) if fmt == "labelstudio" else ("",)
    if gzipped:
        return CACHE.body((*key, "gzip"), lambda: gzip.compress(render(fmt, r), compresslevel=6, mtime=0))
    build = FORMATS[fmt].render
    if build is None:
        raise ValueError(f"format {fmt} is written to a file (write_dataset_file), not rendered")
    return CACHE.body(key, lambda: build(r))


def write_dataset_file(
    sessions: SessionFactory, storage: Storage, rendering: Rendering
) -> StagedObject:
    """The `dataset` export written to a staging file, which the caller sends and discards
    (VideoMissing when the surgery has no video). Nothing is left behind when it fails."""
    with transaction(sessions) as session:
        surgery = session.get(surgery_models.Surgery, rendering.surgery_id)
        video = surgery.upload("video") if surgery is not None else None
        if video is None:
            raise video_missing(rendering.surgery_id)
        key, timestamps = video.storage_key, frame_timestamps(storage, video)
    staged = storage.stage()
    try:
        with storage.local_path(key) as path:
            write_dataset(
                staged.write, rendering.enc, rendering.frames, surgery_id=rendering.surgery_id, video=path,
                timestamps=timestamps, frame_count=rendering.frame_count,
            )
    except BaseException:
        staged.discard()
        raise
    return staged


def _timestamps(enc: SegmentationEncodings, frames: list[int]) -> dict[str, float]:
    return {str(i): enc.frames[i].timestamp_s for i in frames}


def _png_zip(enc: SegmentationEncodings, frames: list[int], frame_count: int) -> bytes:
    width = index_width(frame_count, PNG_ZIP_DIGITS)
    buffer = _io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_STORED) as archive:  # PNGs are compressed
        for i in frames:
            archive.writestr(zip_info(f"{i:0{width}d}.png"), enc.frames[i].png)
        index = {
            "segmentation_id": str(enc.segmentation_id),
            "frame_numbering": "0-based",
            "timestamps_s": _timestamps(enc, frames),
        }
        archive.writestr(zip_info("frames.json"), json.dumps(index, indent=1))
    return buffer.getvalue()


def _coco(enc: SegmentationEncodings, frames: list[int], surgery_id: uuid.UUID) -> bytes:
    images: list[dict[str, Any]] = []
    annotations: list[dict[str, Any]] = []
    for i in frames:
        frame = enc.frames[i]
        images.append({
            "id": i, "file_name": f"{frame_name(i)}.jpg", "width": enc.width, "height": enc.height,
            "frame_index": i, "timestamp_s": frame.timestamp_s,
        })
        for category_id, part in enumerate(frame.parts, start=1):
            if part.coco.area == 0:
                continue
            annotations.append({
                "id": len(annotations) + 1,
                "image_id": i,
                "category_id": category_id,
                "segmentation": {"size": list(part.coco.size), "counts": part.coco.counts},
                "area": part.coco.area,
                "bbox": list(part.coco.bbox),
                "iscrowd": 0,
                "score": part.score,
            })
    doc = {
        "info": {
            "description": f"SSTS segmentation {enc.segmentation_id} (version {enc.version}) of surgery {surgery_id}",
            "version": str(enc.version),
            "frame_numbering": "0-based: images[].id is the frame index",
            **({"calibration_quality": enc.calibration_quality} if enc.calibration_quality is not None else {}),
        },
        "images": images,
        "annotations": annotations,
        "categories": [
            {"id": k, "name": name, "supercategory": "instrument"} for k, name in enumerate(enc.labels, start=1)
        ],
    }
    return json.dumps(doc, separators=(",", ":")).encode()


def labelstudio_result(enc: SegmentationEncodings, index: int) -> list[dict[str, Any]]:
    """The `result` of frame `index`'s Label Studio prediction: one brushlabels region per arm
    that the frame shows."""
    frame = enc.frames[index]
    return [
        {
            "id": f"{frame_name(index)}-{label}",
            "from_name": LS_FROM_NAME,
            "to_name": LS_TO_NAME,
            "type": "brushlabels",
            "original_width": enc.width,
            "original_height": enc.height,
            "image_rotation": 0,
            "value": {"format": "rle", "rle": part.labelstudio, "brushlabels": [label]},
        }
        for label, part in zip(enc.labels, frame.parts, strict=True)
        if part.labelstudio is not None
    ]


def labelstudio_model_version(version: int) -> str:
    """The model version of a segmentation version's predictions: the export's, the push's and the ML backend's."""
    return f"ssts-segmentation-v{version}"


def labelstudio_prediction(enc: SegmentationEncodings, index: int) -> dict[str, Any]:
    """Frame `index`'s Label Studio prediction (`model_version`, `score`, `result`): the labelstudio
    export's and the ML backend's (server/labelstudio)."""
    score = enc.frames[index].score
    return {
        "model_version": labelstudio_model_version(enc.version),
        "score": score,  # how sure the segmentation is of the frame (lowest: the most worth correcting)
        "result": labelstudio_result(enc, index),
    }


def frame_path(surgery_id: uuid.UUID, index: int) -> str:
    """The route of frame `index`'s JPEG."""
    return f"/v1/surgeries/{surgery_id}/frames/{index}.jpg"


def _labelstudio(
    enc: SegmentationEncodings, frames: list[int], surgery_id: uuid.UUID, base_url: str, links: SignedLinks | None
) -> bytes:
    tasks = []
    root = base_url.rstrip("/")
    for i in frames:
        frame = enc.frames[i]
        path = frame_path(surgery_id, i)
        tasks.append({
            "data": {
                "image": root + (links.sign(path) if links is not None else path),
                "frame": i,
                "surgery": str(surgery_id),
                "timestamp_s": frame.timestamp_s,
            },
            "predictions": [labelstudio_prediction(enc, i)],
        })
    return json.dumps(tasks, separators=(",", ":")).encode()


def calibration_meta(meta: ET.Element, enc: SegmentationEncodings) -> None:
    """`<ssts_calibration verdict= calibration= version=>` with a `<reason>` each (an element
    CVAT's importer skips), when the segmentation's calibration was judged."""
    quality = enc.calibration_quality
    if quality is None:
        return
    element = ET.SubElement(meta, "ssts_calibration", {
        "verdict": str(quality["verdict"]), "calibration": str(quality["calibration_id"]),
        "version": str(quality["version"]),
    })
    for reason in quality["reasons"]:
        ET.SubElement(element, "reason").text = str(reason)


def _cvat(enc: SegmentationEncodings, frames: list[int], surgery_id: uuid.UUID) -> bytes:
    root = ET.Element("annotations")
    ET.SubElement(root, "version").text = "1.1"
    meta = ET.SubElement(root, "meta")
    task = ET.SubElement(meta, "task")
    ET.SubElement(task, "name").text = f"surgery {surgery_id} segmentation v{enc.version}"
    ET.SubElement(task, "size").text = str(len(frames))
    labels = ET.SubElement(task, "labels")
    for name in enc.labels:
        label = ET.SubElement(labels, "label")
        ET.SubElement(label, "name").text = name
        ET.SubElement(label, "type").text = "mask"
    calibration_meta(meta, enc)
    # The frame index -> timestamp mapping (an element CVAT's importer skips; frames are 0-based).
    mapping = ET.SubElement(meta, "ssts_frames", {"numbering": "0-based", "surgery": str(surgery_id)})
    for i in frames:
        ET.SubElement(
            mapping, "frame", {"id": str(i), "name": frame_name(i), "timestamp_s": repr(enc.frames[i].timestamp_s)}
        )
    for i in frames:
        frame = enc.frames[i]
        image = ET.SubElement(
            root, "image",
            {"id": str(i), "name": frame_name(i), "width": str(enc.width), "height": str(enc.height)},
        )
        for name, part in zip(enc.labels, frame.parts, strict=True):
            if part.cvat is None:
                continue
            rle = part.cvat
            ET.SubElement(image, "mask", {
                "label": name, "source": "auto", "occluded": "0",
                "rle": ", ".join(str(c) for c in rle.counts),
                "left": str(rle.left), "top": str(rle.top), "width": str(rle.width), "height": str(rle.height),
                "z_order": "0",
            })
    return bytes(ET.tostring(root, encoding="utf-8", xml_declaration=True))


# Every format, in one place: GET .../masks?format= takes these names (docs/api.md).
FORMATS: dict[str, ExportFormat] = {
    "png-zip": ExportFormat("application/zip", "masks.zip", lambda r: _png_zip(r.enc, r.frames, r.frame_count)),
    "coco": ExportFormat("application/json", "coco.json", lambda r: _coco(r.enc, r.frames, r.surgery_id)),
    "labelstudio": ExportFormat(
        "application/json", "labelstudio.json",
        lambda r: _labelstudio(r.enc, r.frames, r.surgery_id, r.base_url, r.links),
    ),
    "cvat": ExportFormat("application/xml", "cvat.xml", lambda r: _cvat(r.enc, r.frames, r.surgery_id)),
    "cvat-mask": ExportFormat("application/zip", "cvat-mask.zip", lambda r: cvat_mask_zip(r.enc, r.frames)),
    "cvat-video": ExportFormat(
        "application/xml", "cvat-video.xml",
        lambda r: cvat_video_xml(r.enc, r.frames, r.surgery_id, r.frame_count),
    ),
    "dataset": ExportFormat("application/zip", "dataset.zip", None),
}
