"""Segment a stream of frames with a trained network, a batch at a time.

`Segmenter.segment` pulls `batch_size` frames from its iterable, segments them and yields
their results before pulling more, so a video of any length passes through in constant
memory (feed it `ssts_engine.io.iter_frames`).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as nnf
from numpy.typing import NDArray

from ..errors import SstsError
from ..field_of_view import field_of_view_from_dict
from ..suggestions import CONTESTED_PROBABILITY
from ._device import inference_precision, resolve_device
from ._preprocess import check_frame, images_to_tensor
from .checkpoint import Checkpoint


@dataclass(frozen=True, eq=False)
class SegmentedFrame:
    """One frame's result on the frame's own grid: tool probability (H, W) float32 in 0..1
    and mask (H, W) uint8 0/1 (probability >= threshold)."""

    index: int
    probability: NDArray[np.float32]
    mask: NDArray[np.uint8]


def frame_confidence(probability: NDArray[np.float32], tool: NDArray[np.bool_]) -> float:
    """How sure the network is of a frame's mask, in 0..1 (1: certain), whether or not it shows a tool.

    The mean of 2 max(p, 1 - p) - 1 over the contested pixels: those of the mask and those with some
    tool probability. The plain background of a frame is left out, so it does not drown an
    uncertain region; a frame where no pixel is contested is certain (1.0), tool or no tool.
    """
    if probability.shape != tool.shape:
        raise SstsError(f"probability {probability.shape} and mask {tool.shape} must have one shape")
    contested = tool | (probability >= CONTESTED_PROBABILITY)
    if not contested.any():
        return 1.0
    p = probability[contested].astype(np.float64)
    return float(np.clip(np.abs(2.0 * p - 1.0).mean(), 0.0, 1.0))


@dataclass
class InferenceStats:
    """Frames segmented so far and the seconds spent on them in the segmenter (resizing,
    the network, resizing back), not in reading the frames or in the caller."""

    frames: int = 0
    seconds: float = 0.0

    @property
    def frames_per_second(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else 0.0


class Segmenter:
    """Runs a checkpoint's network on frames of any size.

    Args:
        checkpoint: from `checkpoint_from_bytes`.
        device: "auto" (CUDA, then MPS, then CPU), "cpu", "cuda", "cuda:N" or "mps".
        batch_size: frames per forward pass; also how many frames are held at once.
        threshold: None takes the checkpoint's.
        mixed_precision: None: float16 on CUDA, float32 elsewhere; True: bfloat16 too on a CPU
            with AMX (about twice as fast); False: float32 everywhere (`inference_precision`).

    Where the checkpoint's calibration records the camera's field of view, pixels outside
    it are never tool (probability 0): they show nothing.

    Attributes:
        stats: totals over every `segment` call, for throughput.
        precision: the type the network runs in (torch.float16, torch.bfloat16), None for float32.
    """

    def __init__(
        self,
        checkpoint: Checkpoint,
        device: str = "auto",
        batch_size: int = 4,
        threshold: float | None = None,
        mixed_precision: bool | None = None,
    ) -> None:
        if batch_size < 1:
            raise SstsError(f"batch_size must be at least 1, got {batch_size}")
        self.threshold = checkpoint.threshold if threshold is None else float(threshold)
        if not 0 < self.threshold < 1:
            raise SstsError(f"threshold must be in (0, 1), got {self.threshold}")
        self.device = resolve_device(device)
        self.batch_size = batch_size
        self.input_size = checkpoint.input_size
        self.model = checkpoint.model.to(self.device).eval()
        self.precision = inference_precision(self.device, mixed_precision)
        self.stats = InferenceStats()
        fov = checkpoint.calibration.get("field_of_view")
        self.field_of_view = field_of_view_from_dict(fov) if isinstance(fov, dict) else None
        self._views: dict[tuple[int, int], NDArray[np.bool_]] = {}

    def segment(self, frames: Iterable[tuple[int, NDArray[np.uint8]]]) -> Iterator[SegmentedFrame]:
        """Segment (index, RGB uint8 (H, W, 3)) pairs lazily, in order.

        Raises:
            SstsError: a frame that is not RGB uint8 (H, W, 3); the message names its index.
        """
        source = iter(frames)
        while True:
            chunk = list(itertools.islice(source, self.batch_size))
            if not chunk:
                return
            start = time.perf_counter()
            results = self._segment_batch(chunk)
            self.stats.seconds += time.perf_counter() - start
            self.stats.frames += len(results)
            # Results are yielded after the clock stops: the caller's time is not ours.
            yield from results

    def _view(self, width: int, height: int) -> NDArray[np.bool_] | None:
        if self.field_of_view is None:
            return None
        if (width, height) not in self._views:
            self._views[(width, height)] = self.field_of_view.mask(width, height)
        return self._views[(width, height)]

    def _segment_batch(self, chunk: list[tuple[int, NDArray[np.uint8]]]) -> list[SegmentedFrame]:
        images = []
        for index, image in chunk:
            image = np.asarray(image)
            check_frame(image, f"frame {index}")
            images.append(image)
        x = images_to_tensor(images, self.input_size).to(self.device)
        autocast = torch.autocast(
            device_type=self.device.type, dtype=self.precision or torch.float32, enabled=self.precision is not None
        )
        with torch.inference_mode(), autocast:
            probability = torch.sigmoid(self.model(x).float())
            out = []
            for (index, _), image, p in zip(chunk, images, probability, strict=True):
                h, w = image.shape[:2]
                full = nnf.interpolate(p[None], size=(h, w), mode="bilinear", align_corners=False)[0, 0]
                prob = full.clamp(0.0, 1.0).cpu().numpy().astype(np.float32, copy=False)
                view = self._view(w, h)
                if view is not None:
                    prob = np.where(view, prob, np.float32(0.0))
                out.append(SegmentedFrame(int(index), prob, (prob >= self.threshold).astype(np.uint8)))
        return out
