"""A stand-in for the few REST endpoints of CVAT that `clients.cvat.push` and `pull` call
through cvat-sdk.

Why a stand-in: CVAT's server (Django, PostgreSQL, Redis, its frame decoding) cannot run on
the test machine, and `push` talks to it only through the official cvat-sdk, whose client
needs an HTTP server to talk to. So the stand-in is kept as thin as the SDK allows and is
built on the SDK's own models both ways: every answer is an SDK response model (TaskRead,
DataMetaRead, PaginatedLabelList, LabeledData) serialised with the SDK's `to_json`, which the
SDK then reads back with its type checks on; every request body is read into the SDK's
request model of that endpoint (PatchedTaskWriteRequest, PatchedLabeledDataRequest, ...) with
the SDK's validation, and a body that does not validate is answered 400 and kept in
`invalid`. What it keeps of a task is only what a push reads and changes: its size, frames,
labels and shapes.

A pull's export runs as CVAT runs it: `POST /api/tasks/{id}/dataset/export?format=...` answers
202 with an RqId, `GET /api/requests/{rq_id}` the Request (finished, with its `result_url`),
and that URL the file: for "CVAT for images 1.1", a zip of `annotations.xml` written from the
task's shapes as CVAT's dumper writes them (every frame an `<image>`, named `frame_NNNNNN` in
a video task and by its file in a task of images; a mask's `rle` its points but the last four,
which are its box's left, top, right and bottom, inclusive).
"""

from __future__ import annotations

import datetime as dt
import io
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import parse_qs, urlsplit

import PIL.Image
from cvat_sdk import models
from cvat_sdk.api_client import Configuration
from cvat_sdk.api_client.model_utils import to_json, validate_and_convert_types

from .stubs import Reply, Request, StubServer

UPDATED = dt.datetime(2026, 1, 1, tzinfo=dt.UTC)
CHUNK_FRAMES = 8
EXPORT_FORMAT = "CVAT for images 1.1"


def parse_as(model: Any, doc: Any) -> Any:
    """`doc` (JSON) read into the SDK model `model`, validated as the SDK validates."""
    return validate_and_convert_types(doc, (model,), ["body"], True, True, configuration=Configuration())


@dataclass
class CvatTask:
    """The state of one task: what GET answers and PATCH changes."""

    id: int
    size: int
    width: int
    height: int
    chunk_type: str = "video"  # "imageset" for a task of images
    image_names: list[str] | None = None
    project_id: int | None = None
    labels: list[Any] = field(default_factory=list)  # models.Label
    shapes: list[Any] = field(default_factory=list)  # models.LabeledShape
    next_id: int = 100

    def new_id(self) -> int:
        self.next_id += 1
        return self.next_id

    def add_label(self, name: str, type: str = "mask", color: str = "#808080") -> int:
        label_id = self.new_id()
        self.labels.append(
            models.Label._from_openapi_data(
                name=name,
                id=label_id,
                color=color,
                type=type,
                attributes=[],
                sublabels=[],
                has_parent=False,
                task_id=None if self.project_id else self.id,
                project_id=self.project_id,
            )
        )
        return label_id

    def add_shape(self, label_id: int, frame: int, source: str, points: list[float] | None = None) -> int:
        shape_id = self.new_id()
        self.shapes.append(
            models.LabeledShape._from_openapi_data(
                type="mask",
                label_id=label_id,
                frame=frame,
                points=points or [0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
                id=shape_id,
                source=source,
                occluded=False,
                z_order=0,
                rotation=0.0,
                outside=False,
                group=0,
                attributes=[],
                elements=[],
            )
        )
        return shape_id


class CvatStub:
    """`with CvatStub(task) as cvat:` serves `task` at `cvat.url`; `cvat.requests` lists what came.

    `refuse_create_after`: answer 400 to the create PATCH after this many were accepted.
    `fail_export`: the export's background request fails with this message."""

    def __init__(
        self, task: CvatTask, *, refuse_create_after: int | None = None, fail_export: str | None = None
    ) -> None:
        self.task = task
        self.refuse_create_after = refuse_create_after
        self.fail_export = fail_export
        self.exports: list[dict[str, str]] = []  # the query of each export asked for
        self.creates = 0
        self.invalid: list[str] = []
        self.logins: list[Any] = []
        self._server = StubServer(self._handle)
        self.url = self._server.url
        self.requests = self._server.requests

    def __enter__(self) -> CvatStub:
        self._server.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self._server.__exit__(None, None, None)

    def patches(self, path: str) -> list[Request]:
        return [r for r in self.requests if r.method == "PATCH" and urlsplit(r.path).path == path]

    def _handle(self, request: Request) -> Reply:
        url = urlsplit(request.path)
        query = {k: v[0] for k, v in parse_qs(url.query).items()}
        routes: dict[tuple[str, str], Callable[[Request, dict[str, str]], Reply]] = {
            ("POST", "/api/auth/login"): self._login,
            ("GET", f"/api/tasks/{self.task.id}"): lambda r, q: self._json(self._task_read()),
            ("PATCH", f"/api/tasks/{self.task.id}"): self._patch_labels(models.PatchedTaskWriteRequest, "task"),
            ("GET", f"/api/projects/{self.task.project_id}"): lambda r, q: self._json(self._project_read()),
            ("PATCH", f"/api/projects/{self.task.project_id}"): self._patch_labels(
                models.PatchedProjectWriteRequest, "project"
            ),
            ("GET", f"/api/tasks/{self.task.id}/data/meta"): lambda r, q: self._json(self._meta()),
            ("GET", f"/api/tasks/{self.task.id}/data/"): self._chunk,
            ("GET", "/api/labels"): self._labels,
            ("GET", f"/api/tasks/{self.task.id}/annotations/"): lambda r, q: self._json(self._annotations()),
            ("PATCH", f"/api/tasks/{self.task.id}/annotations/"): self._patch_annotations,
            ("POST", f"/api/tasks/{self.task.id}/dataset/export"): self._export,
            ("GET", f"/api/requests/{self._rq_id}"): self._export_request,
            ("GET", f"/files/{self._rq_id}.zip"): self._export_file,
        }
        route = routes.get((request.method, url.path))
        if route is None:
            return Reply.json(404, {"detail": "Not found."})
        return route(request, query)

    # ---- answers, each an SDK response model

    @staticmethod
    def _json(model: Any, status: int = 200) -> Reply:
        return Reply.json(status, to_json(model))

    def _task_read(self) -> Any:
        t = self.task
        return models.TaskRead._from_openapi_data(
            jobs=models.JobsSummary._from_openapi_data(completed=0, validation=0, count=1),
            labels=models.LabelsSummary._from_openapi_data(url=f"{self.url}/api/labels?task_id={t.id}"),
            id=t.id,
            name="surgery",
            size=t.size,
            updated_date=UPDATED,
            data_chunk_size=CHUNK_FRAMES,
            project_id=t.project_id,
            organization=None,
            data_original_chunk_type=t.chunk_type,
            data_compressed_chunk_type=t.chunk_type,
            mode="interpolation" if t.chunk_type == "video" else "annotation",
            dimension="2d",
        )

    def _project_read(self) -> Any:
        return models.ProjectRead._from_openapi_data(
            tasks=models.TasksSummary._from_openapi_data(count=1),
            labels=models.LabelsSummary._from_openapi_data(
                url=f"{self.url}/api/labels?project_id={self.task.project_id}"
            ),
            id=self.task.project_id,
            name="project",
            organization=None,
        )

    def _meta(self) -> Any:
        t = self.task
        names = t.image_names if t.chunk_type == "imageset" else ["op.mp4"]
        assert names is not None
        frames = [
            models.FrameMeta._from_openapi_data(name=name, related_files=0, width=t.width, height=t.height)
            for name in names
        ]
        return models.DataMetaRead._from_openapi_data(
            chunks_updated_date=UPDATED,
            frames=frames,
            deleted_frames=[],
            size=t.size,
            start_frame=0,
            stop_frame=t.size - 1,
            frame_filter="",
        )

    def _chunk(self, request: Request, query: dict[str, str]) -> Reply:
        """An image task's chunk (what cvat-sdk's TaskDataset reads frames from): a zip of
        the chunk's frames as JPEGs, in frame order; black, of the task's size."""
        t = self.task
        if t.chunk_type != "imageset" or query.get("type") != "chunk" or t.image_names is None:
            return Reply.json(400, {"detail": f"no such chunk: {query}"})
        first = int(query["number"]) * CHUNK_FRAMES
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w") as archive:
            for name in t.image_names[first : first + CHUNK_FRAMES]:
                jpeg = io.BytesIO()
                PIL.Image.new("RGB", (t.width, t.height)).save(jpeg, "JPEG")
                archive.writestr(name, jpeg.getvalue())
        return Reply(200, buffer.getvalue(), content_type="application/zip")

    def _labels(self, request: Request, query: dict[str, str]) -> Reply:
        if query.get("task_id") != str(self.task.id):
            return Reply.json(400, {"detail": f"expected task_id={self.task.id}, got {query}"})
        page = models.PaginatedLabelList._from_openapi_data(
            count=len(self.task.labels), results=self.task.labels, next=None, previous=None
        )
        return self._json(page)

    def _annotations(self) -> Any:
        return models.LabeledData._from_openapi_data(version=0, tags=[], shapes=self.task.shapes, tracks=[])

    # ---- the export of a pull: a background request, then its file

    @property
    def _rq_id(self) -> str:
        return f"export-task-{self.task.id}"

    def _export(self, request: Request, query: dict[str, str]) -> Reply:
        self.exports.append(query)
        if query.get("format") != EXPORT_FORMAT:
            return Reply.json(400, {"detail": f"the stand-in exports {EXPORT_FORMAT} only, not {query.get('format')}"})
        return self._json(models.RqId._from_openapi_data(rq_id=self._rq_id), status=202)

    def _export_request(self, request: Request, query: dict[str, str]) -> Reply:
        failed = self.fail_export is not None
        return self._json(
            models.Request._from_openapi_data(
                status=models.RequestStatus("failed" if failed else "finished"),
                id=self._rq_id,
                operation=models.RequestDataOperation._from_openapi_data(
                    type="export:dataset", target="task", task_id=self.task.id, format=EXPORT_FORMAT
                ),
                created_date=UPDATED,
                message=self.fail_export or "",
                result_url=None if failed else f"{self.url}/files/{self._rq_id}.zip",
            )
        )

    def _export_file(self, request: Request, query: dict[str, str]) -> Reply:
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w") as archive:
            archive.writestr("annotations.xml", self.annotations_xml())
        return Reply(200, buffer.getvalue(), content_type="application/zip")

    def annotations_xml(self) -> bytes:
        """The task's labels and mask shapes as CVAT for images 1.1."""
        t = self.task
        root = ET.Element("annotations")
        ET.SubElement(root, "version").text = "1.1"
        meta = ET.SubElement(ET.SubElement(root, "meta"), "task")
        ET.SubElement(meta, "id").text = str(t.id)
        ET.SubElement(meta, "size").text = str(t.size)
        labels = ET.SubElement(meta, "labels")
        for label in t.labels:
            element = ET.SubElement(labels, "label")
            ET.SubElement(element, "name").text = str(label.name)
            ET.SubElement(element, "type").text = str(label.type)
        names = {int(label.id): str(label.name) for label in t.labels}
        for frame in range(t.size):
            name = t.image_names[frame] if t.chunk_type == "imageset" and t.image_names else f"frame_{frame:06d}"
            image = ET.SubElement(
                root, "image", {"id": str(frame), "name": name, "width": str(t.width), "height": str(t.height)}
            )
            for shape in t.shapes:
                if int(shape.frame) != frame or str(shape.type) != "mask":
                    continue
                *counts, left, top, right, bottom = (int(v) for v in shape.points)
                ET.SubElement(image, "mask", {
                    "label": names[int(shape.label_id)], "source": str(shape.source), "occluded": "0",
                    "rle": ", ".join(map(str, counts)), "left": str(left), "top": str(top),
                    "width": str(right - left + 1), "height": str(bottom - top + 1), "z_order": "0",
                })
        return bytes(ET.tostring(root, encoding="utf-8", xml_declaration=True))

    # ---- changes, each body read into the SDK's request model

    def _parse(self, model: Any, request: Request) -> Any:
        try:
            return parse_as(model, request.json())
        except Exception as exc:
            self.invalid.append(f"{request.method} {request.path}: {exc}")
            return None

    def _patch_labels(self, model: Any, what: str) -> Callable[[Request, dict[str, str]], Reply]:
        def patch(request: Request, query: dict[str, str]) -> Reply:
            body = self._parse(model, request)
            if body is None:
                return Reply.json(400, {"detail": "invalid body"})
            if what == "task" and self.task.project_id is not None:
                return Reply.json(400, {"labels": ["a task of a project has the project's labels"]})
            for label in body.labels:
                self.task.add_label(label.name, str(label.type), label.color)
            return self._json(self._task_read() if what == "task" else self._project_read())

        return patch

    def _patch_annotations(self, request: Request, query: dict[str, str]) -> Reply:
        body = self._parse(models.PatchedLabeledDataRequest, request)
        if body is None:
            return Reply.json(400, {"detail": "invalid body"})
        if query.get("action") == "create":
            if self.refuse_create_after is not None and self.creates >= self.refuse_create_after:
                return Reply.json(400, {"detail": "refused for the test"})
            self.creates += 1
            created = []
            for shape in body.shapes:
                self.task.add_shape(shape.label_id, shape.frame, shape.source, list(shape.points))
                created.append(self.task.shapes[-1])
            return self._json(models.LabeledData._from_openapi_data(version=0, tags=[], shapes=created, tracks=[]))
        if query.get("action") == "delete":
            gone = {s.id for s in body.shapes}
            self.task.shapes = [s for s in self.task.shapes if s.id not in gone]
            return self._json(models.LabeledData._from_openapi_data(version=0, tags=[], shapes=[], tracks=[]))
        return Reply.json(400, {"detail": f"unexpected action {query.get('action')!r}"})

    def _login(self, request: Request, query: dict[str, str]) -> Reply:
        self.logins.append(self._parse(models.LoginSerializerExRequest, request))
        reply = Reply.json(200, {"key": "session"})
        # Both of CVAT's cookies in one header: the SDK reads the header with SimpleCookie.
        reply.headers["Set-Cookie"] = "sessionid=s1; csrftoken=c1"
        return reply
