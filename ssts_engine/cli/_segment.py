"""`ssts train` and `ssts segment`: the surgery's network from its labels, and masks for its video."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
import typer
from numpy.typing import NDArray
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from .. import io
from ..arms import ArmLabeller
from ..errors import SstsError
from ..field_of_view import recorded_view
from ..frames import parse_frame_selection
from ..joints import joints_at_frames, require_coverage
from ._app import app, console

if TYPE_CHECKING:
    from ..segmentation import TrainedModel, TrainingConfig, TrainingProgress

# `..segmentation` (torch, two seconds to import) is imported by the functions that run the
# network, so that `ssts calibrate`, `ssts serve` and a refused option start without it.


def cli_training_config(
    profile_name: str, epochs: int | None, seed: int, device: str, grabcut_labels: bool | None = None
) -> TrainingConfig:
    """The named profile with the command line's overrides, its refusals in the options' words."""
    from ..segmentation import PROFILES, training_config

    if profile_name not in PROFILES:
        raise SstsError(f"--profile must be one of {', '.join(PROFILES)}, got '{profile_name}'")
    if epochs is not None and epochs < 1:
        raise SstsError(f"--epochs must be at least 1, got {epochs}")
    return training_config(profile_name, epochs=epochs, seed=seed, device=device, grabcut_labels=grabcut_labels)


def run_training(
    images: list[NDArray[np.uint8]], masks: list[NDArray[np.uint8]], config: TrainingConfig,
    pretrained: Path | None = None, quiet: bool = False, view: NDArray[np.bool_] | None = None,
) -> TrainedModel:
    """Train with a progress bar (epoch, loss); prints the training's notices."""
    from ..segmentation import train

    weights = io.read_state_dict(pretrained) if pretrained is not None else None
    with Progress(
        TextColumn("training"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[loss]}"),
        TimeElapsedColumn(), console=console, disable=quiet,
    ) as bar:
        task = bar.add_task("training", total=config.epochs, loss="")

        def report(p: TrainingProgress) -> None:
            held = f", held-out IoU {p.heldout_iou:.3f}" if p.heldout_iou is not None else ""
            bar.update(task, completed=p.epoch, loss=f"loss {p.train_loss:.4f}{held}")

        trained = train(images, masks, config, report, pretrained=weights, view=view)
    for notice in trained.notices:
        console.print(f"note: {notice}", highlight=False)
    return trained


def calibration_facts(labels: Path) -> dict[str, Any]:
    """What the checkpoint records of the calibration behind the labels: the calibration.json
    beside the labels folder when there is one."""
    document = labels.parent / "calibration.json"
    if not document.is_file():
        return {"labels": str(labels)}
    doc = json.loads(io.read_text(document))
    keep = ("T_cam_robot", "score", "f1_prime", "method", "frames", "field_of_view")
    return {"labels": str(labels), **{k: doc[k] for k in keep if doc.get(k) is not None}}


def load_training_data(video: Path, labels: Path) -> tuple[list[NDArray[np.uint8]], list[NDArray[np.uint8]]]:
    """The labelled frames of the video and their masks, checked to lie on the same grid."""
    masks = io.read_mask_folder(labels)
    info = io.probe_video(video)
    outside = [i for i in masks if i >= info.frame_count]
    if outside:
        raise SstsError(
            f"{labels}: masks for frames {outside[:5]} but {video} has {info.frame_count} frames; "
            "give the video the labels were made from"
        )
    frames = io.read_frames(video, sorted(masks))
    for i, mask in masks.items():
        if mask.shape != frames[i].shape[:2]:
            raise SstsError(
                f"{labels / io.mask_filename(i)}: mask is {mask.shape[1]}x{mask.shape[0]} but frame {i} is "
                f"{frames[i].shape[1]}x{frames[i].shape[0]}; labels must lie on the video's raw pixel grid"
            )
    order = sorted(masks)
    return [frames[i] for i in order], [masks[i] for i in order]


@app.command("train")
def train_command(
    video: Annotated[Path, typer.Option(help="Endoscope video the labels were made from")],
    labels: Annotated[Path, typer.Option(help="Labels folder (NNNNN.png) written by `ssts calibrate`")],
    out: Annotated[Path, typer.Option(help="Checkpoint to write (.ckpt, safetensors)")],
    profile_name: Annotated[str, typer.Option("--profile", help="fast (CPU default) or paper")] = "fast",
    pretrained: Annotated[
        Path | None, typer.Option(help="torchvision-format resnet18 state dict for the encoder")
    ] = None,
    epochs: Annotated[int | None, typer.Option(help="Override the profile's epoch count")] = None,
    grabcut_labels: Annotated[
        bool | None,
        typer.Option(
            "--grabcut-labels/--no-grabcut-labels",
            help="Refine the labels with GrabCut before training (default: the profile's; fast: on, paper: off)",
        ),
    ] = None,
    seed: Annotated[int, typer.Option()] = 0,
    device: Annotated[str, typer.Option(help="auto (CUDA, then MPS, then CPU), cpu, cuda or mps")] = "auto",
    quiet: Annotated[bool, typer.Option(help="No progress bar")] = False,
) -> None:
    """Fine-tune the segmentation network on the calibration's labels; write a checkpoint."""
    from ..segmentation import checkpoint_to_bytes

    config = cli_training_config(profile_name, epochs, seed, device, grabcut_labels)
    images, masks = load_training_data(video, labels)
    facts = calibration_facts(labels)
    trained = run_training(images, masks, config, pretrained, quiet, recorded_view(facts, images[0]))
    io.write_checkpoint(out, checkpoint_to_bytes(trained, facts))
    h = trained.history
    console.print(
        f"trained on {len(trained.train_frames)} frames ({len(trained.heldout_frames)} held out) in "
        f"{h.elapsed_s:.0f} s on {trained.device}; kept epoch {h.best_epoch} of {len(h.train_loss)}"
        + (f", held-out IoU {h.heldout_iou[h.best_epoch - 1]:.3f}" if h.heldout_iou else "")
        + f"; wrote {out}"
    )


def selected_frames(video: Path, selection: str | None) -> tuple[Iterator[tuple[int, NDArray[np.uint8]]], int]:
    """Stream the selected frames of the video (all without a selection) and their count."""
    info = io.probe_video(video)
    if selection is None:
        return io.iter_frames(video), info.frame_count
    wanted = parse_frame_selection(selection, info.frame_count)
    chosen = set(wanted)
    stream = (f for f in io.iter_frames(video, wanted[0], wanted[-1] + 1) if f[0] in chosen)
    return stream, len(wanted)


def arm_regions(
    calibration: dict[str, Any], video: Path, joints: Path | None, surgery: Path | None, selection: str | None
) -> Callable[[int, NDArray[np.uint8]], NDArray[np.uint8]]:
    """What `segment` does to each frame's mask after the network: with a joint log and the
    surgery, drop the regions that no arm's projection at the model's T* overlaps (see
    `ArmLabeller.label`); without them, nothing."""
    if joints is None and surgery is None:
        return lambda _index, mask: mask
    if joints is None or surgery is None:
        raise SstsError("--joints and --surgery go together: give both, or neither to keep every region")
    if "T_cam_robot" not in calibration:
        raise SstsError(
            "the model records no T_cam_robot (it was trained from labels without their calibration.json): "
            "train it from the labels folder `ssts calibrate` wrote, or segment without --joints"
        )
    described = io.load_surgery(surgery)
    info = io.probe_video(video)
    indices = parse_frame_selection(selection, info.frame_count) if selection else list(range(info.frame_count))
    per_frame = joints_at_frames(io.load_joint_log(joints, described), described, info.timestamps[indices], indices)
    require_coverage(per_frame)
    labeller = ArmLabeller(described, np.asarray(calibration["T_cam_robot"], dtype=np.float64))

    def keep(index: int, mask: NDArray[np.uint8]) -> NDArray[np.uint8]:
        labels = labeller.label(mask, per_frame.for_frame(index), drop_unreached=True)
        return np.where(labels != 0, mask, 0).astype(np.uint8)

    return keep


@app.command("segment")
def segment_command(
    video: Annotated[Path, typer.Option(help="Endoscope video to segment")],
    model: Annotated[Path, typer.Option(help="Checkpoint written by `ssts train`")],
    out: Annotated[Path, typer.Option(help="Output folder for NNNNN.png masks (0/255)")],
    frames: Annotated[str | None, typer.Option(help="0-based frames, e.g. 0-299 or 0,10,20 (default: all)")] = None,
    crf: Annotated[bool, typer.Option(help="Dense-CRF post-processing with the frame as appearance term")] = False,
    batch_size: Annotated[int, typer.Option(help="Frames per forward pass")] = 8,
    device: Annotated[str, typer.Option(help="auto (CUDA, then MPS, then CPU), cpu, cuda or mps")] = "auto",
    threshold: Annotated[
        float | None,
        typer.Option(help="Tool probability from which a pixel is tool, in (0, 1) (default: the checkpoint's)"),
    ] = None,
    joints: Annotated[
        Path | None,
        typer.Option(help="Joint log: with --surgery, drop regions no arm's projection (model's T*) overlaps"),
    ] = None,
    surgery: Annotated[Path | None, typer.Option(help="Surgery description JSON, with --joints")] = None,
    mixed_precision: Annotated[
        bool | None,
        typer.Option(
            "--mixed-precision/--no-mixed-precision",
            help="float16 on CUDA, bfloat16 on a CPU with AMX, about twice as fast (default: CUDA only)",
        ),
    ] = None,
    quiet: Annotated[bool, typer.Option(help="No progress bar")] = False,
) -> None:
    """Segment the video with a trained network; write one 0/255 mask PNG per frame."""
    from ..segmentation import Segmenter, segment_video

    checkpoint = io.read_checkpoint(model)
    keep = arm_regions(checkpoint.calibration, video, joints, surgery, frames)
    stream, total = selected_frames(video, frames)  # a bad selection is refused before the network loads
    segmenter = Segmenter(
        checkpoint, device=device, batch_size=batch_size, threshold=threshold, mixed_precision=mixed_precision
    )
    written = 0
    with Progress(
        TextColumn("segmenting"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        console=console, disable=quiet,
    ) as bar:
        task = bar.add_task("segmenting", total=total)
        for result in segment_video(segmenter, stream, crf):
            io.write_mask_png(out / io.mask_filename(result.index), keep(result.index, result.mask))
            written += 1
            bar.update(task, completed=written)
    precision = f" in {str(segmenter.precision).removeprefix('torch.')}" if segmenter.precision else ""
    console.print(
        f"segmented {written} frames at {segmenter.stats.frames_per_second:.1f} frames/s (network only) "
        f"on {segmenter.device}{precision}{' with CRF' if crf else ''}; wrote {out}"
    )
