"""Frames and masks for labelling tools: `/v1/surgeries/{id}/frames/...`, `.../frames.zip` and
`/v1/surgeries/{id}/masks`."""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query, Request, Response
from starlette.responses import StreamingResponse

from ssts_engine import io

from ..auth.deps import BearerToken, CurrentOrg, FrameReader
from ..auth.errors import LinkExpired, LinkInvalid, TokenInvalid, TokenMissing
from ..auth.links import SignedLinks
from ..deps import RuntimeDep, SessionDep, StorageDep, public_base_url
from ..errors import InvalidRequest, ProblemError, problem_responses
from ..jobs.errors import FrameNotFound
from ..routing import CommittingRoute
from ..runtime import Runtime
from ..segmentations.errors import SegmentationNotFound
from ..surgeries.errors import SurgeryNotFound
from ..surgeries.service import frame_timestamps, get_surgery
from . import service
from .archives import StagedFileResponse, stream_zip
from .errors import (
    ExportFormatUnknown,
    FrameSelectionInvalid,
    FramesNotSegmented,
    NoSegmentation,
    VideoMissing,
    video_missing,
)
from .frames import iter_frames, read_frame
from .labels import index_width
from .links import frame_links, video_frame
from .schemas import FrameLinks

router = APIRouter(route_class=CommittingRoute, prefix="/v1/surgeries/{surgery_id}", tags=["exports"])

SegmentationQuery = Annotated[
    uuid.UUID | None, Query(description="A segmentation of the surgery; the newest when absent.")
]
FRAMES_ZIP_DIGITS = 6  # frames.zip's names: `frame_000123.jpg`, as CVAT names a video's frames


def _errors(*errors: type[ProblemError]) -> dict[int | str, dict[str, Any]]:
    return problem_responses(TokenMissing, TokenInvalid, InvalidRequest, SurgeryNotFound, *errors)


@router.get(
    "/frames/{frame}.jpg",
    summary="One frame of the video as JPEG (0-based)",
    description="A bearer token, or a signed link (`expires`, `signature`) from a labelstudio export or `.../link`.",
    responses={200: {"content": {"image/jpeg": {}}}, **_errors(LinkInvalid, LinkExpired, VideoMissing, FrameNotFound)},
    response_class=Response,
)
def get_frame(
    surgery_id: uuid.UUID, frame: int, org: FrameReader, session: SessionDep, storage: StorageDep
) -> Response:
    surgery = get_surgery(session, org, surgery_id)
    video = video_frame(surgery, frame)
    key = video.storage_key

    def build() -> bytes:
        timestamps = frame_timestamps(storage, video)
        with storage.local_path(key) as path:
            return io.encode_jpeg(read_frame(path, frame, timestamps))

    body = service.FRAME_CACHE.body(("jpg", key, frame), build)
    return Response(body, media_type="image/jpeg", headers={"Cache-Control": "private, max-age=3600"})


@router.get(
    "/frames.zip",
    summary="Frames of the video as JPEGs in a zip (0-based), streamed",
    description="`frame_NNNNNN.jpg` per frame (quality 90; more digits when the video has a million frames "
    "or more, so that names sort). A bearer token.",
    responses={200: {"content": {"application/zip": {}}}, **_errors(VideoMissing, FrameSelectionInvalid)},
    response_class=Response,
)
def get_frames_zip(
    surgery_id: uuid.UUID,
    org: CurrentOrg,
    session: SessionDep,
    storage: StorageDep,
    frames: Annotated[
        str | None, Query(description="0-based frames: 'a-b' (inclusive), '1,5,9', or absent for every frame.")
    ] = None,
) -> Response:
    surgery = get_surgery(session, org, surgery_id)
    video = surgery.upload("video")
    if video is None:
        raise video_missing(surgery_id)
    frame_count = int(video.info["frame_count"])
    wanted = service.parse_selection(frames, frame_count) if frames is not None else list(range(frame_count))
    timestamps = frame_timestamps(storage, video)
    key, width = video.storage_key, index_width(frame_count, FRAMES_ZIP_DIGITS)

    def members() -> Iterator[tuple[str, bytes]]:
        with storage.local_path(key) as path:
            for i, rgb in iter_frames(path, wanted, timestamps):
                yield f"frame_{i:0{width}d}.jpg", io.encode_jpeg(rgb)

    name = f"surgery-{surgery_id}-frames.zip"
    return StreamingResponse(
        stream_zip(members()), media_type="application/zip",
        headers={"Content-Disposition": f'attachment; filename="{name}"'},
    )


@router.get(
    "/frames/{frame}/mask.png",
    summary="The 0/255 mask of one frame (0-based) from the newest segmentation",
    description="A bearer token, or a signed link (`expires`, `signature`) from `.../link`.",
    responses={
        200: {"content": {"image/png": {}}},
        **_errors(LinkInvalid, LinkExpired, NoSegmentation, SegmentationNotFound, FrameNotFound),
    },
    response_class=Response,
)
def get_frame_mask(
    surgery_id: uuid.UUID,
    frame: int,
    org: FrameReader,
    session: SessionDep,
    storage: StorageDep,
    segmentation_id: SegmentationQuery = None,
) -> Response:
    surgery = get_surgery(session, org, surgery_id)
    segmentation = service.latest_segmentation(session, surgery, segmentation_id)
    encodings = service.encodings_of(session, storage, segmentation, surgery.upload("video"))
    if frame not in encodings.frames:
        raise FrameNotFound(
            f"segmentation {segmentation.id} (version {segmentation.version}) has no mask for frame {frame}; "
            "segment that frame with a segment job"
        )
    # The union of the arms, 0/255, whatever the stored encoding.
    return Response(encodings.frames[frame].png, media_type="image/png")


@router.post(
    "/frames/{frame}/link",
    summary="Signed links to one frame's JPEG and mask (0-based), valid without a token until they expire",
    responses=_errors(VideoMissing, FrameNotFound),
)
def post_frame_link(
    surgery_id: uuid.UUID, frame: int, request: Request, org: CurrentOrg, session: SessionDep, runtime: RuntimeDep
) -> FrameLinks:
    surgery = get_surgery(session, org, surgery_id)
    return frame_links(surgery, frame, runtime.link_signer(), public_base_url(request))


@router.get(
    "/masks",
    summary="The masks as pre-annotations: " + ", ".join(service.FORMATS),
    responses={
        200: {
            "content": {
                "application/zip": {},
                "application/json": {},
                "application/xml": {},
            }
        },
        **_errors(
            ExportFormatUnknown, FrameSelectionInvalid, NoSegmentation, SegmentationNotFound, FramesNotSegmented,
            VideoMissing,
        ),
    },
    response_class=Response,
)
def get_masks(
    surgery_id: uuid.UUID,
    request: Request,
    token: BearerToken,
    runtime: RuntimeDep,
    format: Annotated[str, Query(description=", ".join(service.FORMATS) + " (docs/api.md).")],
    frames: Annotated[
        str | None, Query(description="0-based frames: 'a-b' (inclusive), '1,5,9', or absent for all segmented.")
    ] = None,
    segmentation_id: SegmentationQuery = None,
    links: Annotated[
        Literal["signed", "plain"],
        Query(description="labelstudio: image URLs signed (no token needed until they expire) or plain."),
    ] = "signed",
) -> Response:
    # A plain `def`: one thread-pool hop for the token check, the lookups and the (cached) body.
    # The export is what labelling tools fetch many of at once, and each hop costs more than the
    # lookups: the token is checked here, in the route's one query, not by a dependency of its own.
    gzipped = service.accepts_gzip(", ".join(request.headers.getlist("accept-encoding")))
    query = MasksQuery(token, surgery_id, format, frames, segmentation_id, links, gzipped)
    return masks_response(runtime, query, public_base_url(request))


@dataclass(frozen=True)
class MasksQuery:
    """An export request's parameters, as `get_masks` documents them."""

    token: str
    surgery_id: uuid.UUID
    format: str
    frames: str | None
    segmentation_id: uuid.UUID | None
    links: str
    gzipped: bool  # the client accepts gzip


def masks_response(runtime: Runtime, query: MasksQuery, base_url: str) -> Response:
    """The export (raises the route's ProblemErrors). Its one query reads no ORM object; a
    process that has not cached the segmentation's encodings loads them once, and a body once
    rendered is answered from the cache (`service.render`)."""
    surgery_id, segmentation_id = query.surgery_id, query.segmentation_id
    source = service.export_source(runtime.engine, query.token, surgery_id, segmentation_id)
    fmt = service.check_format(query.format)
    spec = service.FORMATS[fmt]
    encodings = service.source_encodings(runtime.sessions, runtime.storage, source, surgery_id, segmentation_id)
    segmented = list(encodings.frames)
    video = source.video_info
    frame_count = int(video["frame_count"]) if video is not None else max(segmented, default=-1) + 1
    wanted = service.select_frames(query.frames, segmented, frame_count)
    signed = None
    if fmt == "labelstudio" and query.links == "signed":
        signer = runtime.link_signer()
        signed = SignedLinks(signer, source.organisation_id, signer.expiry())
    rendering = service.Rendering(encodings, wanted, surgery_id, base_url, signed, frame_count)
    name = f"surgery-{surgery_id}-v{encodings.version}-{spec.file_name}"
    headers = {"Content-Disposition": f'attachment; filename="{name}"', "Vary": "Accept-Encoding"}
    if spec.render is None:
        if video is None:
            raise video_missing(surgery_id)
        staged = service.write_dataset_file(runtime.sessions, runtime.storage, rendering)
        return StagedFileResponse(staged, media_type=spec.media_type, headers=headers)  # PNGs: no gzip
    body = service.render(fmt, rendering, gzipped=query.gzipped)
    if query.gzipped:
        headers["Content-Encoding"] = "gzip"
    return Response(body, media_type=spec.media_type, headers=headers)
