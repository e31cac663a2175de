"""Signed links to one frame's JPEG and mask, for clients that hand URLs to a labelling tool."""

from __future__ import annotations

import datetime as dt

from ..auth.links import LinkSigner, SignedLinks
from ..jobs.errors import FrameNotFound
from ..surgeries import models as surgery_models
from .errors import video_missing
from .schemas import FrameLinks
from .service import frame_path


def video_frame(surgery: surgery_models.Surgery, frame: int) -> surgery_models.Upload:
    """The surgery's video, if it has frame `frame` (0-based).

    Raises:
        VideoMissing: no video uploaded yet.
        FrameNotFound: the frame is outside the video.
    """
    video = surgery.upload("video")
    if video is None:
        raise video_missing(surgery.id)
    frame_count = int(video.info["frame_count"])
    if not 0 <= frame < frame_count:
        raise FrameNotFound(f"the video has frames 0-{frame_count - 1} (0-based); there is no frame {frame}")
    return video


def frame_links(surgery: surgery_models.Surgery, frame: int, signer: LinkSigner, base_url: str) -> FrameLinks:
    """Signed URLs of the frame's JPEG and of its mask (newest segmentation, read when fetched)."""
    video_frame(surgery, frame)
    links = SignedLinks(signer, surgery.organisation_id, signer.expiry())
    root = base_url.rstrip("/")
    image = frame_path(surgery.id, frame)
    return FrameLinks(
        image=root + links.sign(image),
        mask=root + links.sign(image.removesuffix(".jpg") + "/mask.png"),
        expires=links.expires,
        expires_at=dt.datetime.fromtimestamp(links.expires, dt.UTC),
    )
