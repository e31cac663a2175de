"""API shapes of the frame routes that answer JSON."""

from __future__ import annotations

import datetime as dt

from pydantic import BaseModel, Field


class FrameLinks(BaseModel):
    """Signed links to one frame: they need no token until they expire."""

    image: str = Field(description="URL of the frame's JPEG, signed.")
    mask: str = Field(description="URL of the frame's mask PNG (newest segmentation when fetched), signed.")
    expires: int = Field(description="Expiry of both links, Unix seconds.")
    expires_at: dt.datetime = Field(description="The same expiry, ISO 8601 UTC.")
