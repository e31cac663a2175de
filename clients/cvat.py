"""CVAT: a file of a surgery's masks that CVAT imports, or the masks pushed into a CVAT task.

`export`: CVAT for images 1.1 XML, bare or zipped. CVAT's "CVAT 1.1" importer takes an XML
file, or a zip holding `annotations.xml` at its root (CVAT's docs, "CVAT for images":
"Uploaded file: an XML file or a ZIP file"). Import it into a CVAT task made from the same
frames (`frame_NNNNNN.jpg`, 0-based: CVAT matches images by name).

`push`: the masks as shapes of type "mask" in a task made from the surgery's video (or from
its frames as `frame_NNNNNN` images), through CVAT's REST API with the official `cvat-sdk`
(`pip install 'ssts-client[cvat]'`). Frame n of the video is the task's frame n. The push
checks the task first (its frame count and size must be the video's), creates the arms'
mask labels the task lacks, adds the new shapes and then deletes the ones it replaces: on
each frame it pushes, the masks of the arms' labels whose source is "auto" (what a push or
`cvat-cli task auto-annotate` left). A shape a labeller drew is "manual", and CVAT marks an
"auto" shape that a labeller reshaped "semi-auto": both are kept.

`pull`: the other way, the task's annotations exported by CVAT as "CVAT for images 1.1"
without images (a zip of `annotations.xml`), cut to the frames a labeller drew or edited on,
and sent to the SSTS server as the surgery's corrections. The task is checked as for a push
first: frame n must be the video's frame n.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ._cvat_masks import MaskShape, frame_index, frame_name, read_export
from ._http import atomic_file
from .client import Client
from .corrections import SOURCE_CHARS, Labels
from .errors import ClientError
from .exports import Frames, frame_set
from .models import CorrectionsStored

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


# The colours of labelstudio.label_config's labels, so that an arm looks the same in both tools.
ARM_COLOURS = ("#ff0000", "#0000ff", "#00c000", "#ff9900", "#cc00cc", "#00cccc")
# Shapes per PATCH: a shape of a 760x570 frame carries a few hundred to a few thousand numbers.
BATCH_SHAPES = 500
OUR_SOURCE = "auto"


class CvatError(ClientError):
    """CVAT refused a call or cannot be reached, or the task cannot take the surgery's masks."""


@dataclass(frozen=True)
class PushResult:
    """What a push changed in the task."""

    task_id: int
    frames: int
    shapes_created: int
    shapes_removed: int
    labels_created: list[str]

    def to_json(self) -> dict[str, Any]:
        return {
            "task_id": self.task_id,
            "frames": self.frames,
            "shapes_created": self.shapes_created,
            "shapes_removed": self.shapes_removed,
            "labels_created": self.labels_created,
        }


def push(
    client: Client,
    surgery_id: str,
    *,
    cvat_url: str,
    task_id: int,
    access_token: str | None = None,
    user: str | None = None,
    password: str | None = None,
    frames: Frames = None,
    segmentation_id: str | None = None,
    batch_shapes: int = BATCH_SHAPES,
) -> PushResult:
    """Put the surgery's masks (the newest segmentation, or `segmentation_id`) into CVAT task
    `task_id` as shapes of type "mask", one per frame and arm, replacing the shapes of an
    earlier push on those frames (see the module's docstring).

    Credentials: a personal access token (`access_token`), or `user` and `password`.

    Raises:
        CvatError: CVAT refused or cannot be reached, `cvat-sdk` is not installed, or the
            task's frames are not the video's (then nothing is changed in CVAT).
        ApiError: the SSTS server refused (no segmentation, bad frames, ...).
    """
    surgery = client.surgeries.get(surgery_id)
    if surgery.video is None:
        raise CvatError(f"surgery {surgery_id} has no video: upload it, segment it, then push")
    with _connect(cvat_url, access_token, user, password) as cvat:
        with _cvat_errors(cvat_url, f"task {task_id}"):
            task = cvat.tasks.retrieve(task_id)
            check_task_frames(task, task.get_meta(), surgery.video.info, surgery_id)
        with tempfile.TemporaryDirectory(prefix="ssts-cvat-") as tmp:
            xml = client.masks.download(
                surgery_id, "cvat", Path(tmp) / "cvat.xml", frames=frames, segmentation_id=segmentation_id
            )
            exported = read_export(xml)
        with _cvat_errors(cvat_url, f"task {task_id}"):
            label_ids, created_labels = ensure_mask_labels(cvat, task, exported.labels)
            replaced = replaced_shapes(task.get_annotations().shapes, set(label_ids.values()), exported.frames)
            shapes = [_shape_request(m, label_ids[m.label]) for m in exported.masks]
            _create_shapes(task, shapes, batch_shapes)
        # The new masks are in: a failure now leaves the earlier ones too, which a push again removes.
        with _cvat_errors(cvat_url, f"task {task_id}, removing the earlier masks; push again to remove them"):
            _delete_shapes(task, replaced)
    return PushResult(task_id, len(exported.frames), len(shapes), len(replaced), created_labels)


# CVAT's name of the format the server reads as format=cvat.
EXPORT_FORMAT = "CVAT for images 1.1"
# Seconds between cvat-sdk's polls of an export CVAT prepares in the background.
EXPORT_POLL_S = 1
# The sources of shapes no labeller changed: a push's or auto-annotation's, and an imported file's.
UNTOUCHED_SOURCES = frozenset({OUR_SOURCE, "file"})


@dataclass(frozen=True)
class PullResult:
    """What a pull found in the task, sent, and what the server stored of it."""

    task_id: int
    frames_exported: int  # the task's frames, as CVAT exported them
    frames_sent: list[int]  # those sent: the ones a labeller drew or edited on, or those asked for
    corrections: CorrectionsStored | None  # None when no frame was sent

    def to_json(self) -> dict[str, Any]:
        answer = self.corrections.raw if self.corrections is not None else {"stored": [], "flagged": []}
        return {
            "task_id": self.task_id, "frames_exported": self.frames_exported, "frames_sent": self.frames_sent,
            **answer,
        }


def pull(
    client: Client,
    surgery_id: str,
    *,
    cvat_url: str,
    task_id: int,
    access_token: str | None = None,
    user: str | None = None,
    password: str | None = None,
    frames: Frames = None,
    labels: Labels | None = None,
    source: str | None = None,
) -> PullResult:
    """Send the annotations of CVAT task `task_id` to surgery `surgery_id` as corrections: the
    task's "CVAT for images 1.1" export without images (`format=cvat`), cut to the frames that
    are corrections. The server stores each frame sent, or refuses them all and says why.

    CVAT's export lists every frame of the task, those no labeller looked at too, and keeps a
    push's masks as they were pushed. So, by default, a frame is sent when it holds a shape a
    labeller drew or reshaped: one whose source is not "auto" (a push's, auto-annotation's) nor
    "file" (an upload's). A frame where the labeller only deleted masks or changed a label shows
    nothing of that; `frames` ("a-b", "1,5,9" or indices) sends exactly the frames given instead.

    Args:
        labels: the task's label of each arm where they are not the arms' names (label -> arm).
        source: kept with the corrections; default `cvat {cvat_url}/tasks/{task_id}`.

    Raises:
        CvatError: CVAT refused, cannot be reached or failed the export, `cvat-sdk` is not
            installed, or the task's frames are not the video's (then nothing is sent).
        ApiError: the SSTS server refused the annotations.
        ValueError: `frames` is not a frame selection.
    """
    from cvat_sdk.core.proxies.types import Location

    chosen = frame_set(frames)
    surgery = client.surgeries.get(surgery_id)
    if surgery.video is None:
        raise CvatError(f"surgery {surgery_id} has no video: its frames are what CVAT's annotations are matched to")
    with (
        _connect(cvat_url, access_token, user, password) as cvat,
        tempfile.TemporaryDirectory(prefix="ssts-cvat-") as tmp,
    ):
        with _cvat_errors(cvat_url, f"task {task_id}"):
            task = cvat.tasks.retrieve(task_id)
            check_task_frames(task, task.get_meta(), surgery.video.info, surgery_id)
        target = Path(tmp) / "annotations.zip"
        with _cvat_errors(cvat_url, f"task {task_id}, exporting its annotations as {EXPORT_FORMAT}"):
            written = task.export_dataset(
                EXPORT_FORMAT, target, include_images=False, location=Location.LOCAL,
                status_check_period=EXPORT_POLL_S,
            )
        root = _exported_annotations(Path(written or target), task_id)
    exported, sent = _keep_corrected(root, chosen)
    if not sent:
        return PullResult(task_id, exported, [], None)
    where = f"cvat {cvat_url.rstrip('/')}/tasks/{task_id}"
    body = ET.tostring(root, encoding="utf-8", xml_declaration=True)
    stored = client.corrections.put(surgery_id, body, "cvat", labels=labels, source=source or where[:SOURCE_CHARS])
    return PullResult(task_id, exported, sent, stored)


def _exported_annotations(path: Path, task_id: int) -> ET.Element:
    """The `annotations.xml` of CVAT's export zip, parsed."""
    try:
        with zipfile.ZipFile(path) as archive:
            return ET.fromstring(archive.read(ANNOTATIONS_NAME))
    except (zipfile.BadZipFile, KeyError, ET.ParseError) as exc:
        raise CvatError(
            f"CVAT's {EXPORT_FORMAT} export of task {task_id} is not a zip of a readable {ANNOTATIONS_NAME} ({exc})"
        ) from exc


def _keep_corrected(root: ET.Element, chosen: set[int] | None) -> tuple[int, list[int]]:
    """Drop from the export the `<image>`s that are no corrections: those outside `chosen`, or
    (`chosen` None) those with no shape a labeller drew or reshaped. The number of images
    exported, and the frames kept (the task's frame n is the video's: `check_task_frames`)."""
    images = root.findall("image")
    kept: list[int] = []
    for image in images:
        frame = int(image.get("id", "-1"))
        touched = any(shape.get("source", "manual") not in UNTOUCHED_SOURCES for shape in image)
        if (frame in chosen) if chosen is not None else touched:
            kept.append(frame)
        else:
            root.remove(image)
    return len(images), kept


def check_task_frames(task: Any, meta: Any, video: dict[str, Any], surgery_id: str) -> None:
    """Refuse a task whose frames are not the video's: another count, another size, or (a
    task of images) images not named `frame_NNNNNN` in order."""
    count, width, height = int(video["frame_count"]), int(video["width"]), int(video["height"])
    fix = "make the task from the surgery's video as uploaded (every frame: no start, stop or step)"
    if int(task.size) != count:
        raise CvatError(
            f"CVAT task {task.id} has {task.size} frames but surgery {surgery_id}'s video has {count}: {fix}"
        )
    images = task.data_original_chunk_type == "imageset"
    for k, frame in enumerate(meta.frames if images else meta.frames[:1]):
        if (int(frame.width), int(frame.height)) != (width, height):
            raise CvatError(
                f"CVAT task {task.id}'s frame {k} is {frame.width}x{frame.height} but the video's frames are "
                f"{width}x{height}: {fix}"
            )
        if images and frame_index(frame.name) != k:
            raise CvatError(
                f"CVAT task {task.id}'s frame {k} is the image {frame.name!r}, not {frame_name(k)}: make the task "
                "from the video, or from its frames named frame_NNNNNN.jpg (0-based) and sorted by name"
            )


def ensure_mask_labels(cvat: Any, task: Any, names: list[str]) -> tuple[dict[str, int], list[str]]:
    """The task's label id of each name, after creating the mask labels it lacks (in the
    task's project when it has one: a task of a project has the project's labels)."""
    from cvat_sdk import models

    have = {label.name: label for label in task.get_labels() if not getattr(label, "parent_id", None)}
    for name in names:
        kind = str(getattr(have[name], "type", "any")) if name in have else "mask"
        if kind not in ("mask", "any"):
            raise CvatError(
                f"CVAT task {task.id}'s label {name!r} is of type {kind!r}; the masks need a label of type "
                f"mask (or any): rename that label, or remove it so that the push creates a mask label"
            )
    missing = [name for name in names if name not in have]
    if missing:
        new = [
            models.PatchedLabelRequest(name=name, type="mask", color=ARM_COLOURS[names.index(name) % len(ARM_COLOURS)])
            for name in missing
        ]
        if task.project_id is not None:
            cvat.projects.retrieve(task.project_id).update(models.PatchedProjectWriteRequest(labels=new))
        else:
            task.update(models.PatchedTaskWriteRequest(labels=new))
        have = {label.name: label for label in task.get_labels() if not getattr(label, "parent_id", None)}
    return {name: int(have[name].id) for name in names}, missing


def replaced_shapes(shapes: Iterable[Any], label_ids: set[int], frames: Iterable[int]) -> list[Any]:
    """The shapes a push replaces: masks of our labels with source "auto" on the pushed frames."""
    pushed = set(frames)
    return [
        s for s in shapes
        if s.label_id in label_ids and str(s.type) == "mask" and s.source == OUR_SOURCE and s.frame in pushed
    ]


def _shape_request(mask: MaskShape, label_id: int) -> Any:
    from cvat_sdk import models

    return models.LabeledShapeRequest(
        type="mask", frame=mask.frame, label_id=label_id, points=mask.points(), source=OUR_SOURCE,
        occluded=False, z_order=0, attributes=[],
    )


def _create_shapes(task: Any, shapes: Sequence[Any], batch: int) -> None:
    """Add the shapes in batches; if a batch is refused, delete the batches already added."""
    from cvat_sdk import models

    added: list[Any] = []
    try:
        for i in range(0, len(shapes), batch):
            data, _ = task.api.partial_update_annotations(
                "create", task.id, patched_labeled_data_request=models.PatchedLabeledDataRequest(
                    shapes=list(shapes[i : i + batch]), tags=[], tracks=[]
                ),
            )
            added.extend(data.shapes)
    except BaseException:
        if added:
            _delete_shapes(task, added)
        raise


def _delete_shapes(task: Any, shapes: Sequence[Any]) -> None:
    """Delete shapes as `Task.remove_annotations` does: PATCH ?action=delete with the shapes."""
    from cvat_sdk import models

    if not shapes:
        return
    task.api.partial_update_annotations(
        "delete", task.id, patched_labeled_data_request=models.PatchedLabeledDataRequest(
            shapes=[models.LabeledShapeRequest(**s.to_dict()) for s in shapes], tags=[], tracks=[]
        ),
    )


@contextlib.contextmanager
def _connect(url: str, access_token: str | None, user: str | None, password: str | None) -> Iterator[Any]:
    """A logged-in cvat_sdk Client (closed, and a password session logged out, at the end)."""
    try:
        from cvat_sdk import Client as CvatClient
        from cvat_sdk.core.client import AccessTokenCredentials, PasswordCredentials
        from cvat_sdk.core.exceptions import InvalidHostException
    except ImportError as exc:
        raise CvatError(f"pushing to CVAT needs cvat-sdk ({exc}): pip install 'ssts-client[cvat]'") from exc
    if access_token:
        credentials: Any = AccessTokenCredentials(access_token)
    elif user and password:
        credentials = PasswordCredentials(user, password)
    else:
        raise CvatError(
            "no CVAT credentials: give a personal access token (--cvat-token or CVAT_ACCESS_TOKEN), "
            "or a user and password (CVAT_USER and CVAT_PASSWORD)"
        )
    try:
        cvat = CvatClient(url, check_server_version=False)
    except InvalidHostException as exc:
        raise CvatError(f"CVAT's address {url!r}: {exc}") from exc
    try:
        with _cvat_errors(url, "the login"):
            cvat.login(credentials)
        yield cvat
    finally:
        with contextlib.suppress(Exception):
            cvat.logout()
        cvat.close()


@contextlib.contextmanager
def _cvat_errors(url: str, what: str) -> Iterator[None]:
    """cvat_sdk's and urllib3's errors as one-line CvatErrors."""
    import urllib3
    from cvat_sdk.api_client import exceptions
    from cvat_sdk.core.exceptions import BackgroundRequestException

    try:
        yield
    except BackgroundRequestException as exc:
        raise CvatError(f"CVAT at {url} failed ({what}): {' '.join(str(exc).split())[:300]}") from exc
    except exceptions.ApiException as exc:
        raise CvatError(f"CVAT at {url} answered {exc.status} ({what}): {_error_text(exc.body, exc.reason)}") from exc
    except exceptions.OpenApiException as exc:
        raise CvatError(
            f"CVAT at {url} gave an answer ({what}) that cvat-sdk cannot read ({' '.join(str(exc).split())[:300]}); "
            "use a cvat-sdk of the server's version"
        ) from exc
    except urllib3.exceptions.HTTPError as exc:
        raise CvatError(f"cannot reach CVAT at {url} ({exc}); check --cvat-url") from exc


def _error_text(body: Any, reason: Any) -> str:
    """CVAT's error (DRF's `detail`, or its field errors), in one line."""
    text = body.decode("utf-8", "replace") if isinstance(body, bytes) else str(body or "")
    with contextlib.suppress(ValueError):
        doc = json.loads(text)
        text = str(doc.get("detail") or doc) if isinstance(doc, dict) else str(doc)
    return " ".join(text.split())[:300] or str(reason)
