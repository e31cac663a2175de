"""Writing a synthetic surgery to disk: what a user uploads, and the truth beside it."""

from __future__ import annotations

import json
from collections import deque
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import cv2
import numpy as np

from ..surgery import surgery_to_dict
from ._scene import SyntheticFrame, SyntheticSurgery

# superfast keeps CABAC and the deblocking filter (the artefacts of real recordings) at a
# third of veryfast's cost on noisy frames; the bit rate is fixed by the spec.
_X264_PRESET = "superfast"
_WORKERS = 2
_FIELD_OF_VIEW_PNG = "field_of_view.png"
_AHEAD = 4


@dataclass(frozen=True)
class SyntheticSurgeryFiles:
    """Paths written by `write_synthetic_surgery`."""

    root: Path
    video: Path
    joints: Path
    surgery: Path
    truth: Path
    ground_truth_dir: Path
    # The raw pixels that show the scene (0/255 PNG): 255 everywhere unless the optics light
    # only an image circle or an octagon. The ground truth is 0 beyond it.
    field_of_view: Path
    # The visible pixels of arms the description leaves out (0/255 PNGs, as the truth); None
    # when every arm is modelled. The paper leaves such an instrument out of its metrics.
    distractor_dir: Path | None = None


def write_synthetic_surgery(surgery: SyntheticSurgery, out_dir: Path) -> SyntheticSurgeryFiles:
    """Write video.mp4 (H.264, raw frames), joints.csv, surgery.json, truth.json,
    field_of_view.png, ground_truth/NNNNN.png (0/255) and, where some arm is not modelled,
    distractors/NNNNN.png (0/255). Frames are streamed: one in memory at a time."""
    out_dir = Path(out_dir)
    gt_dir = out_dir / "ground_truth"
    gt_dir.mkdir(parents=True, exist_ok=True)
    distractor_dir = out_dir / "distractors" if any(not a.modelled for a in surgery.spec.arms) else None
    if distractor_dir is not None:
        distractor_dir.mkdir(exist_ok=True)
    files = SyntheticSurgeryFiles(
        root=out_dir,
        video=out_dir / "video.mp4",
        joints=out_dir / "joints.csv",
        surgery=out_dir / "surgery.json",
        truth=out_dir / "truth.json",
        ground_truth_dir=gt_dir,
        field_of_view=out_dir / _FIELD_OF_VIEW_PNG,
        distractor_dir=distractor_dir,
    )
    files.joints.write_text(surgery.joint_log_csv())
    cv2.imwrite(str(files.field_of_view), surgery.field_of_view * np.uint8(255))
    files.surgery.write_text(json.dumps(surgery_to_dict(surgery.surgery), indent=2) + "\n")

    spec = surgery.spec
    rate = Fraction(spec.fps).limit_denominator(1001)
    occlusion: list[float] = []
    gains: list[float] = []
    with av.open(str(files.video), mode="w") as container:
        stream = container.add_stream("libx264", rate=rate)
        stream.width, stream.height = spec.width, spec.height
        stream.pix_fmt = "yuv420p"
        stream.bit_rate = spec.video_bit_rate
        stream.codec_context.time_base = 1 / rate
        stream.options = {"preset": _X264_PRESET}
        for i, f in enumerate(_rendered(surgery)):
            frame = av.VideoFrame.from_ndarray(f.rgb, format="rgb24")
            frame.pts = i
            for packet in stream.encode(frame):
                container.mux(packet)
            cv2.imwrite(str(gt_dir / f"{i:05d}.png"), f.ground_truth * np.uint8(255))
            if distractor_dir is not None:
                cv2.imwrite(str(distractor_dir / f"{i:05d}.png"), f.distractor * np.uint8(255))
            occlusion.append(f.occlusion_fraction)
            gains.append(f.exposure_gain)
        for packet in stream.encode():
            container.mux(packet)

    files.truth.write_text(json.dumps(_truth(surgery, occlusion, gains), indent=2) + "\n")
    return files


def _rendered(surgery: SyntheticSurgery) -> Iterator[SyntheticFrame]:
    """Frames in order, drawn a few ahead on worker threads (OpenCV and numpy release the
    GIL); at most _AHEAD frames are held at once."""
    with ThreadPoolExecutor(max_workers=_WORKERS) as pool:
        pending: deque[Future[SyntheticFrame]] = deque()
        for i in range(surgery.frame_count):
            pending.append(pool.submit(surgery.render, i))
            if len(pending) > _AHEAD:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()


def _truth(surgery: SyntheticSurgery, occlusion: list[float], gains: list[float]) -> dict[str, Any]:
    spec = surgery.spec
    rot, trans = spec.guess_rotation_deg, spec.guess_translation_mm
    names = [a.name for a in surgery.surgery.arms]
    frames = []
    for i in range(surgery.frame_count):
        frames.append(
            {
                "index": i,
                "time_s": float(surgery.frame_times[i]),
                "joints": {
                    n: {
                        "rotation_deg": float(np.degrees(q.rotation)),
                        "insertion_mm": q.insertion,
                        "bending_deg": float(np.degrees(q.bending)),
                    }
                    for n, q in zip(names, surgery.true_joints[i], strict=True)
                },
                "in_contact": bool(surgery.in_contact[i]),
                "occlusion_fraction": occlusion[i],
                "exposure_gain": gains[i],
            }
        )
    return {
        "preset": spec.preset,
        "seed": spec.seed,
        "frame_count": spec.frame_count,
        "fps": spec.fps,
        "T_cam_robot": surgery.T_cam_robot_true.tolist(),
        "pivot_mm": surgery.pivot_cam.tolist(),
        "guess_error": {"rotation_deg": rot, "translation_mm": trans},
        # The lens is in surgery.json (camera.distortion); the field of view is not part of the
        # description format, so it is here and in field_of_view.png.
        "field_of_view": {**surgery.fov.to_dict(), "mask": _FIELD_OF_VIEW_PNG},
        "joint_log_clock": spec.log_clock,
        "frames": frames,
    }
