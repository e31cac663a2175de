"""An auto-annotation function for `cvat-cli task auto-annotate`: each frame's masks, from SSTS.

    export SSTS_TOKEN=...                       # the SSTS API token (never a -p parameter)
    cvat-cli --server-host URL --auth USER task auto-annotate TASK \\
        --function-module clients.cvat_function -p surgery=str:ID -p ssts_url=str:http://ssts:8000 \\
        [-p segmentation=str:SID] [-p skip_unsegmented=bool:true]

cvat-cli imports this module and calls `create(**parameters)` (the `-p` options); the result
has a `spec` (one mask label per arm, named as the arm) and a `detect(context, image)` that
cvat-cli calls once per frame of the task (cvat_sdk.auto_annotation's detection-function
interface). cvat-sdk runs such functions on tasks of images only (it reads their frames from
image chunks, which a video task does not have), and tells a frame by `context.frame_name`,
the image's file name: so the task's images must be the video's frames named
`frame_NNNNNN.jpg` (or .png), NNNNNN the 0-based frame index. `detect` fetches that frame's
masks from the SSTS server (the `cvat` export of the one frame, of one segmentation fixed when
the function is created: the newest unless `segmentation`) and answers them as CVAT mask
shapes, whose points are the export's run lengths followed by the box's corners.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cvat_sdk.auto_annotation as cvataa
import PIL.Image

from ._cvat_masks import frame_index, read_export
from .client import DEFAULT_URL, Client
from .cvat import ARM_COLOURS
from .errors import ApiError, ClientError

TOKEN_ENV = "SSTS_TOKEN"


class SstsMasks:
    """A detection function answering a segmentation's masks, frame by frame."""

    def __init__(
        self, client: Client, surgery_id: str, segmentation_id: str, labels: Sequence[str], *, skip_unsegmented: bool
    ) -> None:
        self._client = client
        self.surgery_id = surgery_id
        self.segmentation_id = segmentation_id
        self.skip_unsegmented = skip_unsegmented
        self._label_ids = {name: i for i, name in enumerate(labels)}
        self.spec = cvataa.DetectionFunctionSpec(
            labels=[
                cvataa.label_spec(name, i, type="mask", color=ARM_COLOURS[i % len(ARM_COLOURS)])
                for i, name in enumerate(labels)
            ]
        )

    def detect(self, context: Any, image: PIL.Image.Image) -> list[Any]:
        """The masks of the frame that `context.frame_name` names, as mask shapes of frame 0
        (cvat-cli sets the frame)."""
        if context.conv_mask_to_poly:
            raise cvataa.BadFunctionError("SSTS answers masks only: run auto-annotate without --conv-mask-to-poly")
        n = frame_index(context.frame_name)
        if n is None:
            raise ClientError(
                f"CVAT frame {context.frame_name!r} is not named frame_NNNNNN: make the task from the video's "
                "frames named frame_NNNNNN.jpg, NNNNNN the 0-based frame index"
            )
        exported = self._frame_export(n)
        if exported is None:
            return []
        size = exported.frames[n]
        if tuple(image.size) != size:
            raise ClientError(
                f"CVAT's frame {context.frame_name!r} is {image.width}x{image.height} but frame {n} of surgery "
                f"{self.surgery_id} is {size[0]}x{size[1]}: make the task from the frames as SSTS serves them"
            )
        shapes = []
        for mask in exported.masks:
            if mask.label not in self._label_ids:
                raise ClientError(f"frame {n}'s mask of {mask.label!r} is not of an arm of surgery {self.surgery_id}")
            shapes.append(cvataa.mask(self._label_ids[mask.label], mask.points()))
        return shapes

    def _frame_export(self, n: int) -> Any:
        with tempfile.TemporaryDirectory(prefix="ssts-cvat-") as tmp:
            try:
                xml = self._client.masks.download(
                    self.surgery_id, "cvat", Path(tmp) / "cvat.xml", frames=[n], segmentation_id=self.segmentation_id
                )
            except ApiError as exc:
                if exc.slug == "frames-not-segmented" and self.skip_unsegmented:
                    return None
                if exc.slug == "frames-not-segmented":
                    raise ClientError(
                        f"frame {n} is not in segmentation {self.segmentation_id} of surgery {self.surgery_id}: "
                        "segment it, or pass -p skip_unsegmented=bool:true to leave such frames empty"
                    ) from exc
                raise
            return read_export(xml)


def create(
    surgery: str,
    ssts_url: str = DEFAULT_URL,
    segmentation: str | None = None,
    skip_unsegmented: bool = False,
) -> SstsMasks:
    """The function of surgery `surgery`'s masks on the SSTS server at `ssts_url` (the token
    from the environment's SSTS_TOKEN), of segmentation `segmentation` or the newest."""
    token = os.environ.get(TOKEN_ENV)
    if not token:
        raise ClientError(f"set {TOKEN_ENV} to an SSTS API token (`ssts token create --org NAME`)")
    client = Client(ssts_url, token)
    segmentations = client.segmentations.list(surgery)
    if segmentation is None:
        if not segmentations:
            raise ClientError(f"surgery {surgery} has no segmentation yet: run a segment or pipeline job")
        chosen = segmentations[0]
    else:
        found = [s for s in segmentations if s.id == segmentation]
        if not found:
            raise ClientError(f"surgery {surgery} has no segmentation {segmentation}")
        chosen = found[0]
    labels = _labels(client, surgery, chosen.encoding)
    return SstsMasks(client, surgery, chosen.id, labels, skip_unsegmented=skip_unsegmented)


def _labels(client: Client, surgery_id: str, encoding: str) -> list[str]:
    """The exports' labels (docs/api.md): the description's arms, or `tool` for a segmentation
    saved before arms were told apart (encoding `binary`)."""
    if encoding == "binary":
        return ["tool"]
    description = client.surgeries.get(surgery_id).description or {}
    return [str(arm["name"]) for arm in description.get("robot", {}).get("arms", [])]
